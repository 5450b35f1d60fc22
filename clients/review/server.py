"""The review page's HTTP server: static page, three.js from npm and a JSON API over the protocol.

Bound to ``127.0.0.1`` only. Every ``/api/`` request must carry the server's random token
(``?token=`` or the ``X-Rigless-Token`` header) unless it runs with ``--no-token``, and a
``Host`` that names this loopback port (so another site's page cannot reach it by DNS
rebinding). The API is a thin proxy of protocol calls made with
:class:`clients.python.client.Client` (one per server thread):

``GET /api/overview``
    ``mesh.list``, the finished animate/walk/motion/retarget jobs of ``job.list`` with their
    quality figures (``job.result`` without vertices, read once per job) and every review of
    ``job.reviews`` (jobs the engine no longer knows included), each with the review files
    found in the review folder.
``GET /api/clip/<job>.glb``
    The job as glTF, written once by the engine's ``export`` into ``<review dir>/<job>.glb``
    (inside the engine's workspace, which must be this server's ``--workspace``) and read
    from there; overviews start the exports of new jobs in the background.
``GET /api/media/<job>/mp4``, ``.../sheet``
    ``<job>.mp4`` and ``<job>_sheet.png`` of the review folder, once rendered.
``POST /api/render/<job>``
    A ``render`` job of the clip writing those two files.
``POST /api/note/<job>``
    ``job.note`` with the JSON body's ``text`` and/or ``status``.

Nothing here imports numpy-heavy engine code: the engine does the work, this only relays.
"""

import json
import mimetypes
import queue
import re
import secrets
import sys
import threading
from http.server import BaseHTTPRequestHandler, ThreadingHTTPServer
from pathlib import Path
from urllib.parse import parse_qs, urlsplit

from clients.python.client import Client, RemoteError
from engine.wire.commands import REVIEW_FIGURES

#: Job kinds that have frames to review.
KINDS = ("animate", "walk", "motion", "retarget")
STATIC = Path(__file__).with_name("static")
#: Where ``scripts/setup.sh`` installs the page's npm packages (``three``; ``playwright-core`` for tests).
ASSETS = Path(__file__).resolve().parents[2] / "out" / "review"
_JOB_ID = re.compile(r"^[A-Za-z0-9_-]{1,64}$")
_TYPES = {".js": "text/javascript", ".mjs": "text/javascript", ".css": "text/css", ".html": "text/html",
          ".glb": "model/gltf-binary", ".mp4": "video/mp4", ".png": "image/png", ".json": "application/json"}


class ApiError(Exception):
    """An API failure: HTTP ``status`` and a protocol-like ``{"code", "message"}``."""

    def __init__(self, status, code, message):
        super().__init__(message)
        self.status, self.code, self.message = status, code, message


class Review:
    """What the handlers share: engine endpoints, workspace, review folder, token, caches.

    Parameters
    ----------
    endpoint, events : str
        The engine's endpoints.
    workspace : str or os.PathLike
        The engine's workspace (``rigless serve --workspace``): exports and renders land there.
    folder : str
        Workspace-relative folder of the review files (``<job>.glb``, ``<job>.mp4``, ``<job>_sheet.png``).
    token : str or None
        Required on every API request; None turns the check off.
    assets : str or os.PathLike
        The npm install folder holding ``node_modules/three``.
    """

    def __init__(self, endpoint, events, workspace=".", folder="review", token=None, assets=ASSETS, timeout=120.0):
        self.endpoint, self.events, self.timeout = endpoint, events, timeout
        self.workspace, self.folder = Path(workspace).resolve(), folder.strip("/") or "review"
        self.token, self.assets = token, Path(assets)
        self.figures = {}         # job id -> its figures (results do not change once done)
        self._clients = queue.Queue()  # idle engine connections
        self._exports = {}        # job id -> threading.Event set once its export ended
        self._export_errors = {}  # job id -> ApiError of a failed export
        self._lock = threading.Lock()
        self._queue = queue.Queue()
        threading.Thread(target=self._exporter, name="review-export", daemon=True).start()

    def call(self, cmd, **args):
        """``cmd``'s result, on an engine connection of the pool (each request has a thread of its
        own, a connection serves one thread at a time); engine errors as :class:`ApiError`."""
        try:
            client = self._clients.get_nowait()
        except queue.Empty:
            client = Client(self.endpoint, self.events, timeout=self.timeout)
        try:
            result = client.call(cmd, **args)
        except RemoteError as exc:
            status = 404 if exc.code in ("unknown_job", "unknown_mesh") else 504 if exc.code == "timeout" else 409
            raise ApiError(status, exc.code, exc.message) from None
        finally:
            self._clients.put(client)
        return result

    def path(self, job, kind):
        """The review file of ``job``: ``glb``, ``mp4`` or ``sheet``, workspace-relative."""
        return f"{self.folder}/{job}" + {"glb": ".glb", "mp4": ".mp4", "sheet": "_sheet.png"}[kind]

    def media(self, job):
        return {kind: (self.workspace / self.path(job, kind)).is_file() for kind in ("glb", "mp4", "sheet")}

    # -- the API ----------------------------------------------------------------------------

    def overview(self):
        meshes = self.call("mesh.list")["meshes"]
        reviews = {r["job"]: r for r in self.call("job.reviews")["reviews"]}
        jobs = []
        for status in self.call("job.list")["jobs"]:
            if status["kind"] not in KINDS or status["state"] != "done":
                continue
            job = status["job"]
            if job not in self.figures and not status.get("evicted"):
                try:
                    result = self.call("job.result", job=job, vertices=False)
                except ApiError as exc:  # evicted or forgotten since job.list answered
                    if exc.code not in ("job_evicted", "unknown_job"):
                        raise
                    status = {**status, "evicted": True}
                else:
                    self.figures[job] = {k: result[k] for k in REVIEW_FIGURES if k in result}
            review = reviews.pop(job, None)
            entry = {"job": job, "kind": status["kind"], "known": True, "evicted": bool(status.get("evicted")),
                     "mesh": status.get("mesh"), "figures": self.figures.get(job, review and review["figures"]),
                     "review": _review(review), "media": self.media(job)}
            if not entry["media"]["glb"] and not entry["evicted"]:
                self.start_export(job)
            jobs.append(entry)
        for job, review in reviews.items():  # reviewed jobs the engine no longer knows (a restart)
            jobs.append({"job": job, "kind": review["kind"], "known": False, "evicted": True, "mesh": review["mesh"],
                         "figures": review["figures"], "review": _review(review), "media": self.media(job)})
        return {"meshes": meshes, "jobs": jobs, "folder": self.folder}

    def clip(self, job):
        """Bytes of ``job``'s glTF, exported by the engine on first use."""
        file = self.workspace / self.path(job, "glb")
        if not file.is_file():
            self.start_export(job).wait(self.timeout)
            with self._lock:
                error = self._export_errors.pop(job, None)
                self._exports.pop(job, None)
            if error is not None:
                raise error
            if not file.is_file():
                raise ApiError(500, "export_missing", f"the engine exported {self.path(job, 'glb')}, but it is not "
                               f"in {self.workspace}: give `rigless review --workspace` the engine's workspace")
        return file

    def start_export(self, job):
        """The event set once ``job``'s export has ended (queued now unless one is under way)."""
        with self._lock:
            if job not in self._exports:
                self._exports[job] = threading.Event()
                self._queue.put(job)
            return self._exports[job]

    def _exporter(self):
        """Exports one job at a time, so the engine is never asked for the same file twice at once."""
        while True:
            job = self._queue.get()
            try:
                self.call("export", job=job, path=self.path(job, "glb"))
            except ApiError as exc:
                with self._lock:
                    self._export_errors[job] = exc
            finally:
                with self._lock:
                    event = self._exports.get(job)
                    if (self.workspace / self.path(job, "glb")).is_file():
                        self._exports.pop(job, None)
                if event is not None:
                    event.set()

    def render(self, job):
        """A ``render`` job writing ``job``'s MP4 and contact sheet into the review folder."""
        outputs = {"mp4": self.path(job, "mp4"), "contact_sheet": self.path(job, "sheet")}
        mesh = self.call("job.status", job=job).get("mesh")
        if mesh is None:
            raise ApiError(409, "job_no_frames", f"job '{job}' is not an animation job")
        return self.call("render", mesh=mesh, job=job, outputs=outputs, camera="three-quarter")

    def note(self, job, body):
        args = {k: body[k] for k in ("text", "status") if body.get(k) is not None}
        return self.call("job.note", job=job, **args)


def _review(record):
    return None if record is None else {"status": record["status"], "notes": record["notes"]}


class Handler(BaseHTTPRequestHandler):
    """One request: static files, npm assets, or the API (see the module docstring)."""

    server_version = "rigless-review"
    review = None  # set on the subclass made by make_server

    def log_message(self, format, *args):  # quiet: the CLI prints the URL, not every request
        pass

    def do_GET(self):
        self._dispatch("GET")

    def do_POST(self):
        self._dispatch("POST")

    def _dispatch(self, method):
        url = urlsplit(self.path)
        parts = [p for p in url.path.split("/") if p]
        try:
            self._check_host()
            if parts[:1] == ["api"]:
                self._check_token(url)
                return self._api(method, parts[1:])
            if method != "GET":
                raise ApiError(405, "bad_method", f"{method} {url.path}")
            if not parts:
                return self._file(STATIC / "index.html")
            if parts[0] == "static" and len(parts) == 2:
                return self._file(_inside(STATIC, parts[1:]))
            if parts[0] == "vendor" and len(parts) > 2 and parts[1] == "three":
                return self._file(_inside(self.review.assets / "node_modules", parts[1:]), cache=True)
            raise ApiError(404, "not_found", url.path)
        except ApiError as exc:
            self._json({"error": {"code": exc.code, "message": exc.message}}, exc.status)
        except (BrokenPipeError, ConnectionResetError):
            pass

    def _check_host(self):
        port = self.server.server_address[1]
        if self.headers.get("Host") not in (f"127.0.0.1:{port}", f"localhost:{port}"):
            raise ApiError(403, "bad_host", "this server answers only to http://127.0.0.1 on its own port")

    def _check_token(self, url):
        token = self.review.token
        given = self.headers.get("X-Rigless-Token") or parse_qs(url.query).get("token", [""])[0]
        if token is not None and not secrets.compare_digest(given.encode(), token.encode()):
            raise ApiError(403, "bad_token", "missing or wrong token: open the URL `rigless review` printed")

    def _api(self, method, parts):
        review = self.review
        route = (method, parts[0] if parts else "")
        if route == ("GET", "overview") and len(parts) == 1:
            return self._json(review.overview())
        if route == ("GET", "clip") and len(parts) == 2 and parts[1].endswith(".glb"):
            return self._file(review.clip(_job_id(parts[1][:-4])), cache=True)
        job = _job_id(parts[1] if len(parts) > 1 else "")
        if route == ("GET", "media") and len(parts) == 3 and parts[2] in ("mp4", "sheet"):
            return self._file(review.workspace / review.path(job, parts[2]))
        if route == ("POST", "render") and len(parts) == 2:
            return self._json(review.render(job))
        if route == ("POST", "note") and len(parts) == 2:
            return self._json(review.note(job, self._body()))
        raise ApiError(404, "not_found", "/api/" + "/".join(parts))

    def _body(self):
        length = int(self.headers.get("Content-Length") or 0)
        if length > 1 << 20:
            raise ApiError(413, "too_large", "a request body is at most 1 MiB")
        try:
            body = json.loads(self.rfile.read(length) or b"{}")
        except ValueError:
            raise ApiError(400, "bad_json", "the body must be a JSON map") from None
        if not isinstance(body, dict):
            raise ApiError(400, "bad_json", "the body must be a JSON map")
        return body

    def _json(self, value, status=200):
        data = json.dumps(value, default=_plain).encode()
        self.send_response(status)
        self.send_header("Content-Type", "application/json")
        self.send_header("Content-Length", str(len(data)))
        self.send_header("Cache-Control", "no-store")
        self.end_headers()
        self.wfile.write(data)

    def _file(self, path, cache=False):
        """Send ``path`` (a byte range of it when asked: videos seek), or 404."""
        if not path.is_file():
            raise ApiError(404, "not_found", f"{path.name} is not there (yet)")
        size = path.stat().st_size
        start, end = 0, size - 1
        ranged = re.fullmatch(r"bytes=(\d*)-(\d*)", self.headers.get("Range", ""))
        if ranged and size and (ranged[1] or ranged[2]):
            if ranged[1]:
                start, end = int(ranged[1]), min(int(ranged[2] or size - 1), size - 1)
            else:
                start = max(0, size - int(ranged[2]))
        self.send_response(206 if ranged else 200)
        self.send_header("Content-Type", _TYPES.get(path.suffix) or mimetypes.guess_type(path.name)[0]
                         or "application/octet-stream")
        self.send_header("Content-Length", str(max(0, end - start + 1)))
        self.send_header("Accept-Ranges", "bytes")
        if ranged:
            self.send_header("Content-Range", f"bytes {start}-{end}/{size}")
        self.send_header("Cache-Control", "private, max-age=3600" if cache else "no-cache")
        self.end_headers()
        with open(path, "rb") as f:
            if end >= start:
                self.connection.sendfile(f, start, end - start + 1)


def _inside(root, parts):
    """``root/parts...`` if it stays inside ``root`` (no ``..``, no link out), else 404."""
    root = root.resolve()
    path = root.joinpath(*parts).resolve()
    if root not in path.parents:
        raise ApiError(404, "not_found", "/".join(parts))
    return path


def _job_id(text):
    if not _JOB_ID.match(text):
        raise ApiError(404, "not_found", f"not a job id: {text[:80]!r}")
    return text


def _plain(value):
    """JSON for numpy scalars and arrays the client decoded."""
    return value.tolist() if hasattr(value, "tolist") else str(value)


def make_server(review, port=0):
    """A :class:`ThreadingHTTPServer` on ``127.0.0.1:port`` (0: a free port) serving ``review``."""
    handler = type("ReviewHandler", (Handler,), {"review": review})
    server = ThreadingHTTPServer(("127.0.0.1", port), handler)
    server.daemon_threads = True
    return server


def url_of(server, token):
    host, port = server.server_address[:2]
    return f"http://{host}:{port}/" + (f"?token={token}" if token else "")


def serve(endpoint, events, port=0, workspace=".", folder="review", no_token=False, assets=ASSETS, out=sys.stdout):
    """Serve the review page until interrupted; prints its URL first."""
    token = None if no_token else secrets.token_urlsafe(18)
    assets = ASSETS if assets is None else Path(assets)
    review = Review(endpoint, events, workspace, folder, token, assets)
    server = make_server(review, port)
    if not (Path(assets) / "node_modules" / "three").is_dir():
        print(f"rigless review: three.js is not installed in {assets} (run `make` or scripts/setup.sh): "
              "the page lists jobs but cannot show them in 3D", file=sys.stderr)
    print(f"rigless review: {url_of(server, token)}", file=out, flush=True)
    try:
        server.serve_forever()
    except KeyboardInterrupt:
        pass
    finally:
        server.server_close()
    return 0
