"""One exception hierarchy for rigless, each error with a stable machine-readable code.

The protocol sends ``error.code`` and ``error.message`` back to clients, so codes never
change once released; messages say what was wrong and what to do about it.
"""


class RiglessError(Exception):
    """Base of every error rigless raises on purpose.

    Parameters
    ----------
    message : str
        What went wrong, in words a user can act on.
    code : str, optional
        Stable machine-readable code; defaults to the class's ``code``.
    details : dict, optional
        Extra machine-readable facts (counts, ids) sent along with the code.
    """

    code = "error"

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


class MeshError(RiglessError):
    """A mesh file or array that cannot be used (``mesh_*`` codes)."""

    code = "mesh_invalid"


class HandleError(RiglessError):
    """A handle definition that cannot be used (``handle_*`` codes)."""

    code = "handle_invalid"


class DeformError(RiglessError):
    """A deformer that cannot be built or a transform it cannot apply."""

    code = "deform_invalid"


class PoseError(RiglessError):
    """A pose, pose step or blend request that cannot be used (``pose_*`` codes)."""

    code = "pose_invalid"


class ArgumentError(RiglessError):
    """A request argument of the wrong type, shape or value."""

    code = "bad_argument"


class RenderError(RiglessError):
    """A render job that failed in its worker (``render_failed``, ``render_timeout``,
    ``render_cancelled``, ``render_output_failed``)."""

    code = "render_failed"


class SelectionError(RiglessError):
    """A selection rule, camera, brush stroke or centre that cannot be used (``selection_*``, ``paint_*``)."""

    code = "selection_invalid"


class ExportError(RiglessError):
    """An animation that cannot be written: bad frames, faces, frame rate or format (``export_*``)."""

    code = "export_invalid"
