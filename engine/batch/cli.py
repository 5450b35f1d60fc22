"""``rigless batch``: run a batch job file on Dask in this process (no engine needed).

The client CLI (:mod:`clients.cli`) hands the subcommand to :func:`main`.
"""

import argparse
import json
import sys

HELP = "run a batch job file (scenes x walk variations x outputs) on Dask, in-process"


def parser():
    p = argparse.ArgumentParser(prog="rigless batch", description=HELP,
                                epilog="example: rigless batch walks.toml --out out/walks --scheduler tcp://farm:8786")
    p.add_argument("jobfile", help="job file (.toml or .json), see docs/batch.md")
    p.add_argument("--out", help="output directory (default: the job file's 'out')")
    p.add_argument("--workspace", help="root the job's paths must stay inside (default: the job file's directory)")
    p.add_argument("--scheduler", help="Dask scheduler address, e.g. tcp://host:8786 (default: a LocalCluster)")
    p.add_argument("--workers", type=int, help="LocalCluster worker processes (default: the machine's cores)")
    p.add_argument("--host", help="LocalCluster scheduler address to listen on (default loopback)")
    p.add_argument("--port", type=int, help="LocalCluster scheduler port (default a free one)")
    p.add_argument("--json", action="store_true", help="print the report (counts, files, records) as JSON")
    return p


def main(name, argv):
    """Run ``rigless batch`` (``name``) with arguments ``argv``; returns ``(exit status, text for
    stdout)``, which the client CLI prints. A coded error exits with its one-line message."""
    from engine.batch import load_job, run_batch, summary
    from engine.errors import RiglessError

    opts = parser().parse_args(argv)
    failed = [0]

    def bar(done, total, record):
        failed[0] += record["status"] == "failed"
        filled = int(done / total * 30)
        sys.stderr.write(f"\r[{'#' * filled}{'.' * (30 - filled)}] {done}/{total} tasks, {failed[0]} failed ")
        sys.stderr.flush()

    try:
        job = load_job(opts.jobfile, opts.workspace)
        report = run_batch(job, opts.out, opts.scheduler, opts.workers, progress=bar, host=opts.host, port=opts.port)
    except RiglessError as exc:
        raise SystemExit(f"\nrigless: {exc.code}: {exc.message}") from None
    except KeyboardInterrupt:
        return 130, None
    sys.stderr.write("\n")
    text = (json.dumps(report.to_dict(), default=str) if opts.json
            else f"{summary(report)}\nreports: {report.json}, {report.csv}")
    return (1 if report.failed else 0), text
