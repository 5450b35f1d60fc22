"""Review commands: ``job.note`` gives a job notes and a status, ``job.reviews`` lists them all.

Jobs live in memory only, but what a reviewer wrote about one must not: each job's review is
one record in the engine's state (the ``review.put`` op, journaled and snapshotted like
meshes), so it survives a restart, with the job's kind, mesh and quality figures copied in
when it was first noted (the job and its frames are gone after a restart; its review is
not). ``job.list`` shows a job's ``review`` (status and notes) while the job is known.
"""

import time

import numpy as np

from engine.errors import ArgumentError
from engine.server.commands.table import command
from engine.wire.commands import REVIEW_FIGURES

#: Longest note, characters, and most notes kept on one job.
MAX_NOTE, MAX_NOTES = 4096, 1000


@command("job.note", mutates=True)
def job_note(ctx, args):
    """Add a note to a job and/or set its review status; the job's review record."""
    job_id, text, status = args["job"], args["text"], args["status"]
    if text is None and status is None:
        raise ArgumentError("job.note needs 'text' (a note) or 'status' (approved, needs_work or none)",
                            code="missing_argument")
    if text is not None and not (text.strip() and len(text) <= MAX_NOTE):
        raise ArgumentError(f"'text' must be a non-empty string of at most {MAX_NOTE} characters")
    review = ctx.state.reviews.get(job_id)
    if review is None:
        job = ctx.jobs.get(job_id)  # unknown_job for an id that was never reviewed nor is known
        review = {"job": job_id, "kind": job.kind, "mesh": None if job.mesh is None else job.mesh.name,
                  "status": None, "notes": [], "figures": _figures(job), "created": time.time()}
    review = dict(review, notes=list(review["notes"]), updated=time.time())
    if text is not None:
        if len(review["notes"]) >= MAX_NOTES:
            raise ArgumentError(f"job '{job_id}' has {MAX_NOTES} notes already, the most one job keeps")
        review["notes"].append({"text": text, "time": review["updated"]})
    if status is not None:
        review["status"] = None if status == "none" else status
    ctx.state.commit({"op": "review.put", "job": job_id, "review": review})
    ctx.jobs.annotate(job_id, {"status": review["status"], "notes": review["notes"]})
    return review


@command("job.reviews")
def job_reviews(ctx, args):
    """Every review record, oldest first, including those of jobs no longer known."""
    return {"reviews": sorted(ctx.state.reviews.values(), key=lambda r: r["created"])}


def _figures(job):
    """The quality figures of ``job``'s result (plain numbers), ``{}`` while it has none."""
    result = job.result if job.state == "done" and job.result is not None else {}
    return {k: _plain(result[k]) for k in REVIEW_FIGURES if k in result}


def _plain(value):
    if isinstance(value, np.generic):
        return value.item()
    if isinstance(value, dict):
        return {k: _plain(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [_plain(v) for v in value]
    return value
