"""Batch reports: ``report.json`` and ``report.csv``, and a plain-text summary table."""

import csv
import io
import json
from dataclasses import dataclass, field
from pathlib import Path

from engine.batch.jobfile import FORMAT

@dataclass
class Report:
    """The records of a batch, in task order, and where the report files went."""

    records: list
    json: Path
    csv: Path
    seconds: float
    counts: dict = field(default_factory=dict)

    @property
    def failed(self):
        return self.counts.get("failed", 0)

    def to_dict(self):
        return {"tasks": len(self.records), **self.counts, "seconds": self.seconds,
                "report": str(self.json), "csv": str(self.csv), "records": self.records}


def write_report(records, out, seconds, workspace):
    """Write ``out/report.json`` and ``out/report.csv`` through ``workspace`` (an
    :class:`engine.core.files.Workspace` holding ``out``); returns the :class:`Report`."""
    out = Path(out)
    counts = {s: sum(r["status"] == s for r in records) for s in ("done", "failed", "skipped")}
    report = Report(records, out / "report.json", out / "report.csv", seconds, counts)
    workspace.write_json(report.json, {"rigless_batch_report": FORMAT, **report.to_dict()})
    params = sorted({k for r in records for k in r["variation"]})
    columns = ["scene", "key", "status", "frames", "fps", "max_foot_slide", "max_foot_error", "seconds",
               "outputs", "error_code", "error_message"] + params
    with io.StringIO(newline="") as f:
        writer = csv.writer(f)
        writer.writerow(columns)
        for r in records:
            error = r.get("error") or {}
            writer.writerow([r["scene"], r["key"], r["status"], r.get("frames", ""), r.get("fps", ""),
                             r.get("max_foot_slide", ""), r.get("max_foot_error", ""),
                             r.get("seconds", {}).get("total", ""), ";".join(r["outputs"]),
                             error.get("code", ""), error.get("message", "")]
                            + [_csv_value(r["variation"].get(p, "")) for p in params])
        workspace.write(report.csv, f.getvalue())
    return report


def summary(report):
    """A plain-text table of a :class:`Report`: one row per task and a totals line."""
    rows = [("scene", "variation", "status", "frames", "slide mm", "seconds", "error")]
    for r in report.records:
        error = r.get("error") or {}
        rows.append((r["scene"], r["key"], r["status"], str(r.get("frames", "")),
                     f"{r['max_foot_slide'] * 1e3:.3f}" if "max_foot_slide" in r else "",
                     f"{r['seconds']['total']:.2f}" if "seconds" in r else "",
                     f"{error['code']}: {_clip(error['message'], 90)}" if error else ""))
    widths = [max(len(row[c]) for row in rows) for c in range(len(rows[0]) - 1)]
    lines = ["  ".join(cell.ljust(w) for cell, w in zip(row, widths)) + "  " + row[-1] for row in rows]
    c = report.counts
    lines.append(f"{len(report.records)} tasks: {c['done']} done, {c['skipped']} skipped (already done), "
                 f"{c['failed']} failed, in {report.seconds:.1f} s")
    return "\n".join(line.rstrip() for line in lines)


def _clip(text, width):
    return text if len(text) <= width else text[:width - 3] + "..."


def _csv_value(value):
    return json.dumps(value) if isinstance(value, list) else value
