"""One exception hierarchy for rigless, each error with a stable machine-readable code.

The protocol sends ``error.code`` and ``error.message`` back to clients, so codes never
change once released; messages say what was wrong and what to do about it. Every exception
the engine raises on purpose is defined here, for every layer (core, wire codec, server,
plugin host, batch); ``docs/protocol.md`` lists every code. A class's ``code`` is its
default; a raise may name a more precise one (``MeshError(..., code="mesh_empty")``).
"""


class RiglessError(Exception):
    """Base of every error rigless raises on purpose.

    Parameters
    ----------
    message : str
        What went wrong, in words a user can act on.
    code : str, optional
        Stable machine-readable code; defaults to the class's ``code``.
    **details
        Extra machine-readable facts (counts, ids) sent along with the code.
    """

    code = "error"

    def __init_subclass__(cls, code=None, **kwargs):
        super().__init_subclass__(**kwargs)
        if code is not None:
            cls.code = code

    def __init__(self, message, code=None, **details):
        super().__init__(message)
        self.message = message
        if code is not None:
            self.code = code
        self.details = details

    def to_dict(self):
        """The error as the protocol's ``{"code", "message"}`` map (plus details)."""
        out = {"code": self.code, "message": self.message}
        if self.details:
            out["details"] = self.details
        return out


# -- the library (engine.core) ------------------------------------------------------------------

class ArgumentError(RiglessError, code="bad_argument"):
    """An argument of the wrong type, shape or value."""


class MeshError(RiglessError, code="mesh_invalid"):
    """A mesh file or array that cannot be used (``mesh_*`` codes)."""


class HandleError(RiglessError, code="handle_invalid"):
    """A handle definition that cannot be used (``handle_*`` codes)."""


class DeformError(RiglessError, code="deform_invalid"):
    """A deformer that cannot be built or a transform it cannot apply."""


class PoseError(RiglessError, code="pose_invalid"):
    """A pose, pose step or blend request that cannot be used (``pose_*`` codes)."""


class SelectionError(RiglessError, code="selection_invalid"):
    """A selection rule, camera, brush stroke or centre that cannot be used (``selection_*``, ``paint_*``)."""


class RigError(RiglessError, code="rig_not_humanoid"):
    """A mesh the humanoid rig cannot read: no upright pair of legs, no arms away from the body,
    a bad axis or an empty handle (``rig_*`` codes)."""


class ClipError(RiglessError, code="clip_invalid"):
    """A motion clip that cannot be read or mapped onto a rig (``clip_*`` codes)."""


class ExportError(RiglessError, code="export_invalid"):
    """An animation that cannot be written: bad frames, faces, frame rate or format (``export_*``)."""


class SceneError(RiglessError, code="scene_invalid"):
    """A scene file that cannot be read or used (``scene_*`` codes)."""


class SecurityError(RiglessError, code="path_outside_workspace"):
    """A path outside the workspace or an unsafe bind (``path_outside_workspace``, ``insecure_bind``)."""


class Cancelled(RiglessError, code="cancelled"):
    """The caller cancelled running work: an animation, a job, a batch."""


class Interrupted(BaseException):
    """Raised asynchronously inside work that did not stop when asked (a cancelled job, a plugin
    past its time limit); a BaseException, so the work's own ``except Exception`` lets it pass."""


# -- the wire, the engine and its helpers -----------------------------------------------------

class CodecError(RiglessError, ValueError, code="bad_array"):
    """A wire frame or array that cannot be decoded (``bad_message``, ``bad_array``)."""


class StateError(RiglessError, code="state_corrupt"):
    """The state directory cannot be read or written (``state_*`` codes)."""


class RenderError(RiglessError, code="render_failed"):
    """A render that failed (``render_failed``, ``render_timeout``, ``render_output_failed``, ...)."""


class PluginError(RiglessError, code="plugin_error"):
    """A plugin failed (``plugin_error``), ran too long (``plugin_timeout``) or is invalid (``plugin_invalid``)."""


class BatchError(RiglessError, code="batch_invalid"):
    """A batch job file that cannot be used (``batch_*`` codes)."""
