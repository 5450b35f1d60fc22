"""The CLI's job progress: tqdm on a terminal, the plain ``[###...]  50% message`` lines elsewhere."""

import io

from clients.cli.progress import JobProgress


class Terminal(io.StringIO):
    def isatty(self):
        return True


def shown(stream, statuses):
    progress = JobProgress(stream)
    for status in statuses:
        progress(status)
    progress.close()
    return stream.getvalue()


STATUSES = [{"state": "running", "progress": 0.25, "message": "frame 6/24"},
            {"state": "running", "progress": 0.5, "message": "frame 12/24"}, {"state": "done", "progress": 1.0}]


def test_a_log_gets_the_plain_lines_of_each_update():
    lines = shown(io.StringIO(), STATUSES).split("\r")
    assert f"[{'#' * 7}{'.' * 23}]  25% {'frame 6/24':<24}" in lines
    assert f"[{'#' * 15}{'.' * 15}]  50% {'frame 12/24':<24}" in lines
    assert lines[-1].rstrip("\n") == f"[{'#' * 30}] 100% {'done':<24}"


def test_a_terminal_gets_a_bar_with_elapsed_and_remaining_time():
    text = shown(Terminal(), STATUSES)
    last = text.rstrip("\n").split("\r")[-1]
    assert last.startswith("100%|") and "| done [" in last and "<" in last
    assert "] 100% done" not in text and "....." not in text  # the terminal layout, not the plain line


def test_progress_outside_0_1_is_clamped():
    lines = shown(io.StringIO(), [{"state": "running", "progress": 1.7}, {"state": "running", "progress": -1}])
    assert "100%" in lines.split("\r")[-3] and "  0%" in lines.split("\r")[-1]


def test_a_message_repeated_by_the_done_state_is_written_once():
    warning = "strained: edges stretch by up to 30.4% (limit 30%)"
    text = shown(io.StringIO(), [{"state": "running", "progress": 0.5, "message": "frame 12/24"},
                                 {"state": "running", "progress": 1.0, "message": warning},
                                 {"state": "done", "progress": 1.0, "message": warning}])
    assert text.count(warning) == 2      # drawn once, and tqdm's closing line (3 before)
