"""What a command handler may use: the engine's state, jobs, workspace, plugins, limits and events."""

import math
from dataclasses import dataclass, field

from engine.errors import RiglessError

#: Largest request frame, bytes (``--max-message``).
MAX_MESSAGE = 256 << 20
#: Largest mesh, vertices (``--max-vertices``).
MAX_VERTICES = 2_000_000
#: Queued plus running jobs (``--max-jobs``).
MAX_JOBS = 4
#: Most frames one animation job may have (``--max-frames``).
MAX_FRAMES = 100_000
#: Largest estimated result of one job, bytes: frames x vertices x 3 coordinates (``--max-job-bytes``).
MAX_JOB_BYTES = 2 << 30
#: Most steps (or hops) of a walk or a motion.
MAX_STEPS = 10_000
#: Highest frame rate of an animation, frames per second.
MAX_FPS = 1000.0
#: Most tasks (scenes x variations) of one batch job.
MAX_TASKS = 10_000
#: Largest file a command reads, bytes (``--max-file-bytes``).
MAX_FILE_BYTES = 256 << 20
#: Bytes of replies held for one connection that does not read them (``--max-backlog-bytes``).
MAX_BACKLOG_BYTES = 512 << 20
#: Finished job results kept in memory (``--max-job-results``), their total bytes
#: (``--max-result-bytes``) and seconds each is kept (``--result-seconds``).
MAX_JOB_RESULTS, MAX_RESULT_BYTES, RESULT_SECONDS = 16, 1 << 30, 3600.0


@dataclass
class Limits:
    """Request and job limits (see ``docs/protocol.md``): exceeding one is a coded error, except the
    last three, which say how long finished job results are kept (:class:`engine.server.jobs.Jobs`)."""

    max_message: int = MAX_MESSAGE
    max_vertices: int = MAX_VERTICES
    max_jobs: int = MAX_JOBS
    max_frames: int = MAX_FRAMES
    max_job_bytes: int = MAX_JOB_BYTES
    max_steps: int = MAX_STEPS
    max_fps: float = MAX_FPS
    max_tasks: int = MAX_TASKS
    max_file_bytes: int = MAX_FILE_BYTES
    max_backlog_bytes: int = MAX_BACKLOG_BYTES
    max_job_results: int = MAX_JOB_RESULTS
    max_result_bytes: int = MAX_RESULT_BYTES
    result_seconds: float = RESULT_SECONDS

    def check_job(self, frames, vertices, itemsize):
        """Refuse a job of ``frames`` frames (a number, possibly huge or infinite) of ``vertices``
        vertices stored ``itemsize`` bytes a coordinate, before it is queued.

        Raises
        ------
        RiglessError
            ``job_too_large``, with the estimate and the limit in the message and in the
            details (``frames``, ``bytes``: integers, or floats past 2^53).
        """
        frames = float(frames)
        size = frames * vertices * 3 * itemsize
        if not (frames <= self.max_frames and size <= self.max_job_bytes):  # NaN and inf fail too
            raise RiglessError(f"this job would make {frames:.4g} frames of {vertices} vertices "
                               f"({size / 2**20:.4g} MiB); the limits are {self.max_frames} frames and "
                               f"{self.max_job_bytes / 2**20:.0f} MiB (see --max-frames, --max-job-bytes): "
                               "use fewer frames or steps", code="job_too_large", frames=_count(frames),
                               bytes=_count(size))


def _count(x):
    """``x`` as an ``int`` when it is one exactly, else as a float (so it can always be sent)."""
    return int(x) if math.isfinite(x) and abs(x) < 2 ** 53 else float(x)


@dataclass
class Context:
    """One engine's parts, handed to every command handler.

    Attributes
    ----------
    state : engine.server.state.State
    jobs : engine.server.jobs.Jobs
    workspace : engine.core.files.Workspace
    publish : callable(topic: str, payload: dict)
        The event sink (thread-safe).
    commands : engine.server.commands.CommandTable
    plugins : engine.pluginhost.registry.Registry
    limits : Limits
    stopping : bool
        Set by ``shutdown``; the request loop ends after the current reply.
    health : callable() -> dict, optional
        The engine's health for ``ping`` (:meth:`engine.server.server.Server.health`).
    """

    state: object
    jobs: object
    workspace: object
    publish: object
    commands: object = None
    plugins: object = None
    limits: Limits = field(default_factory=Limits)
    stopping: bool = False
    health: object = None

    def call(self, cmd, values):
        """Run command ``cmd`` with the plain argument map ``values``; its result map."""
        from engine.server.protocol import Args

        return self.commands.dispatch(self, cmd, Args(values))
