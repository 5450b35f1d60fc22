"""The progress display of a job the CLI follows: a tqdm bar on stderr.

On a terminal the bar also shows the elapsed time and tqdm's estimate of what remains. Anywhere
else (a log file, a pipe, a CI console) every update is the plain line the CLI has always
written, ``\\r[#######.......................]  25% frame 6/24``, so logs read as before.
"""

import sys

from tqdm import tqdm

#: Bar layouts: on a terminal, and the plain line elsewhere.
TERMINAL = "{percentage:3.0f}%|{bar}| {desc} [{elapsed}<{remaining}]"
PLAIN = "[{bar:30}] {percentage:3.0f}% {desc:<24}"


class JobProgress:
    """Called with each ``job.status`` map (``progress`` 0..1, ``state``, ``message``?); :meth:`close` at the end."""

    def __init__(self, stream=None):
        stream = stream or sys.stderr
        terminal = stream.isatty()
        self.shown = None      # the last (description, fraction) drawn: a repeat is not drawn again
        self.bar = tqdm(total=1.0, file=stream, bar_format=TERMINAL if terminal else PLAIN,
                        ascii=None if terminal else ".#", dynamic_ncols=terminal,
                        mininterval=0.1 if terminal else 0.0)

    def __call__(self, status):
        shown = status.get("message") or status["state"], min(max(float(status.get("progress", 0.0)), 0.0), 1.0)
        if shown == self.shown:     # a job's last message comes again with its done state
            return
        self.shown = shown
        self.bar.set_description_str(shown[0], refresh=False)
        self.bar.n = shown[1]
        self.bar.refresh()

    def close(self):
        self.bar.close()
