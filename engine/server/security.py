"""Who may talk to the engine: loopback binds, CurveZMQ keys and the ZAP authenticator.

Binding anything but loopback requires CURVE keys and a ZAP authenticator that admits only
known client public keys. (What the engine may touch on disk is
:class:`engine.core.files.Workspace`.)
"""

import ipaddress
import logging
import os
from pathlib import Path
from urllib.parse import urlsplit

from engine.core.files import Workspace, staging
from engine.errors import SecurityError

log = logging.getLogger(__name__)


def is_loopback(endpoint):
    """Whether a ZeroMQ ``endpoint`` is reachable only from this machine.

    ``ipc://`` and ``inproc://`` count as local; ``tcp://`` hosts must be loopback addresses
    or ``localhost``; anything else (``*``, ``0.0.0.0``, interface names, public addresses) is not.
    """
    parts = urlsplit(endpoint)
    if parts.scheme in ("ipc", "inproc"):
        return True
    host = parts.hostname or ""
    if host == "localhost":
        return True
    try:
        return ipaddress.ip_address(host).is_loopback
    except ValueError:
        return False


def check_binds(endpoints, curve):
    """Refuse non-loopback ``endpoints`` unless ``curve`` (a :class:`Curve`) is configured.

    Raises
    ------
    SecurityError
        ``insecure_bind``, naming the endpoint and how to fix it.
    """
    exposed = [e for e in endpoints if not is_loopback(e)]
    if exposed and curve is None:
        raise SecurityError(
            f"refusing to bind {', '.join(exposed)}: non-loopback addresses need CURVE encryption. "
            "Create keys with `rigless keys DIR` and start with --curve-secret DIR/server.key_secret "
            "--curve-clients DIR/clients, or bind 127.0.0.1", code="insecure_bind")


class Curve:
    """Server CURVE keys plus the directory of client public keys a ZAP authenticator admits.

    Parameters
    ----------
    secret_file : path
        A ``.key_secret`` certificate written by ``rigless keys`` (``zmq.auth`` format).
    clients_dir : path
        Directory of client ``.key`` public certificates.
    """

    def __init__(self, secret_file, clients_dir):
        import zmq.auth

        if not os.path.isfile(secret_file):
            raise SecurityError(f"no CURVE secret key file at '{secret_file}'", code="curve_keys_missing")
        if not os.path.isdir(clients_dir):
            raise SecurityError(f"no CURVE clients directory at '{clients_dir}'", code="curve_keys_missing")
        self.public, self.secret = zmq.auth.load_certificate(secret_file)
        if self.secret is None:
            raise SecurityError(f"'{secret_file}' holds no secret key", code="curve_keys_missing")
        self.clients_dir = os.fspath(clients_dir)
        self._auth = None

    def start(self, context):
        """Start the ZAP authenticator thread on ``context``."""
        from zmq.auth.thread import ThreadAuthenticator

        self._auth = ThreadAuthenticator(context)
        self._auth.start()
        self._auth.configure_curve(domain="*", location=self.clients_dir)
        log.info("CURVE enabled; admitting client keys from %s", self.clients_dir)

    def apply(self, socket):
        """Make ``socket`` a CURVE server with these keys (before ``bind``)."""
        socket.curve_secretkey = self.secret
        socket.curve_publickey = self.public
        socket.curve_server = True

    def stop(self):
        if self._auth is not None:
            self._auth.stop()


def generate_keys(directory):
    """Write a server pair and one client pair under ``directory``; returns their paths.

    Layout: ``server.key`` / ``server.key_secret``, ``client.key`` / ``client.key_secret``, and
    ``clients/client.key`` (the public keys the engine admits). The pairs are made in a private
    folder and then written through :class:`engine.core.files.Workspace` (secrets with mode
    0600 from the start), so no folder on the way can be redirected meanwhile.
    """
    import zmq.auth

    Path(directory).mkdir(parents=True, exist_ok=True)
    place = Workspace(directory)
    written = {}
    with staging() as folder:
        public = {}
        for who in ("server", "client"):
            public[who], secret = zmq.auth.create_certificates(folder, who)
            written[f"{who}_public"] = place.publish(public[who], Path(public[who]).name)
            written[f"{who}_secret"] = place.publish(secret, Path(secret).name, mode=0o600)
        place.publish(public["client"], "clients/client.key")
    return {**{k: str(v) for k, v in written.items()}, "clients_dir": os.fspath(place.root / "clients")}
