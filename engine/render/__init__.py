"""Offscreen review rendering (Open3D in a worker process): :func:`render_job` and :func:`render_frames`;
:func:`check_options` checks a spec's options without rendering.

See :mod:`engine.render.review` for the spec keys and :mod:`engine.render.worker` for the
process that owns Open3D.
"""

from engine.render.review import check_options, render_frames, render_job

__all__ = ["check_options", "render_frames", "render_job"]
