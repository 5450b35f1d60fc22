"""Offscreen review rendering (Open3D in a worker process): :func:`render_job` and :func:`render_frames`.

See :mod:`engine.render.review` for the spec keys and :mod:`engine.render.worker` for the
process that owns Open3D.
"""

from engine.render.review import render_frames, render_job

__all__ = ["render_frames", "render_job"]
