"""The ``batch`` command: run a batch job file (``docs/batch.md``) on Dask as an engine job.

The job file is read and checked before the job is queued, so a bad file fails at once with
a coded error; so is every task's walk, against the same bounds as ``walk`` (its frame count:
the meshes of scene files are read only by the workers), and the number of tasks. Progress
(tasks finished out of all tasks) goes out on ``job.<id>``; the result is the batch report
without per-frame data.
"""

from engine import batch
from engine.core.motion.gait import walk
from engine.errors import BatchError
from engine.server.commands.job import checked_gait
from engine.server.commands.table import command
from engine.server.filelimits import checked_file


@command("batch")
def run(ctx, args):
    """``path`` (job file), ``out?``, ``scheduler?`` (``tcp://host:8786``), ``workers?``."""
    job = batch.load_job(checked_file(ctx.workspace.resolve(args["path"]), ctx.limits.max_file_bytes), ctx.workspace)
    out = ctx.workspace.resolve(args["out"]) if "out" in args else None
    tasks = batch.plan(job, out)
    if len(tasks) > ctx.limits.max_tasks:
        raise BatchError(f"the job has {len(tasks)} tasks; the limit is {ctx.limits.max_tasks}", code="job_too_large")
    for task in tasks:
        checked_gait(ctx.limits, dict(task.walk), walk, 1)

    def work(progress, cancelled):
        def report(done, total, record):
            progress(done / total, message=f"{done}/{total} tasks ({record['scene']}/{record['key']}: "
                                           f"{record['status']})")

        result = batch.run_batch(job, out, args["scheduler"], args["workers"], progress=report, cancelled=cancelled)
        return result.to_dict()

    return {"job": ctx.jobs.submit("batch", work).id}
