"""Issue 33's second round of attacks: the request loop never ends, unread replies are never
lost, stuck jobs are killed, and cheap-to-send requests are refused before they cost anything."""

import threading
import time

import msgpack
import numpy as np
import pytest
import zmq

from clients.python.client import Client, RemoteError
from engine.errors import ArgumentError, RiglessError
from engine.server.context import Limits
from engine.server.jobs import Jobs
from engine.server.protocol import decode_request
from engine.server.server import Config, Server
from engine.wire.codec import pack, unpack
from tests.helpers import EngineProcess, free_ports, grid, local_context
from tests.server.test_job_lifecycle import wait_until


@pytest.fixture
def server(tmp_path):
    """An engine in this process (its gateway a subprocess), with a command ``die`` that raises
    ``SystemExit``; yields ``(server, client)``."""
    endpoint, events = (f"tcp://127.0.0.1:{port}" for port in free_ports(2))
    config = Config(endpoint=endpoint, events=events, workspace=str(tmp_path), warm_up=False)
    server = Server(config)

    def die(ctx, args):
        raise SystemExit("a handler that exits")

    server.commands.add("die", die)
    runner = threading.Thread(target=server.run, daemon=True)
    runner.start()
    with Client(config.endpoint, config.events, timeout=10) as client:
        yield server, client
    server.stop()
    runner.join(20)


def test_a_request_that_exits_is_answered_and_the_loop_keeps_serving(server):
    _, client = server
    with pytest.raises(RemoteError) as error:
        client.call("die")
    assert error.value.code == "internal_error"
    assert client.call("mesh.list") == {"meshes": []}


@pytest.mark.filterwarnings("ignore::pytest.PytestUnhandledThreadExceptionWarning")  # the death on purpose
def test_a_request_loop_killed_on_purpose_is_restarted_and_ping_says_so(server):
    engine, client = server
    engine._requests.put("not a request")  # unpacking it raises outside every guard: the thread dies
    assert wait_until(lambda: engine._restarts == 1, 5)
    assert client.call("mesh.list") == {"meshes": []}
    assert wait_until(lambda: client.ping()["engine"]["restarts"] == 1, 5)
    health = client.ping()["engine"]
    assert health["requests"] == "idle" and health["heartbeat_age"] < 5


class _Death(BaseException):
    """Escapes every guard of the request loop but the thread's own end."""


@pytest.mark.filterwarnings("ignore::pytest.PytestUnhandledThreadExceptionWarning")  # the death on purpose
def test_a_request_whose_loop_dies_answering_it_still_gets_a_coded_reply(server):
    engine, client = server
    original = engine._send_ping

    def die():
        engine._send_ping = original
        raise _Death()

    engine._send_ping = die  # runs after the answer, before the reply is sent
    with pytest.raises(RemoteError) as error:
        client.call("mesh.list")
    assert error.value.code == "internal_error" and "died" in error.value.message
    assert client.call("mesh.list") == {"meshes": []} and engine._restarts == 1


def test_a_result_that_cannot_be_encoded_is_a_coded_reply(server):
    engine, client = server
    engine.commands.add("huge", lambda ctx, args: {"frames": 1 << 70})
    with pytest.raises(RemoteError) as error:
        client.call("huge")
    assert error.value.code == "reply_not_encodable"
    assert client.call("mesh.list") == {"meshes": []}


@pytest.fixture(scope="module")
def small_backlog(tmp_path_factory):
    """An engine that holds at most 256 KiB of unread replies per connection."""
    process = EngineProcess(tmp_path_factory.mktemp("workspace"), extra=["--max-backlog-bytes", str(256 << 10)]).start()
    with process.client() as c:
        V, F = grid(20)
        c.upload("g", V, F)
    yield process
    process.stop()


def pipelined(engine, count, settle=3.0):
    """Send ``count`` ``mesh.get`` without reading, wait ``settle`` seconds, then read every
    reply; the list of replies in arrival order."""
    socket = zmq.Context.instance().socket(zmq.DEALER)
    socket.setsockopt(zmq.LINGER, 0)
    socket.setsockopt(zmq.RCVHWM, 10)  # the client's own queue is tiny: the replies must wait at the gateway
    socket.connect(engine.endpoint)
    try:
        for k in range(count):
            socket.send(pack({"id": k, "cmd": "mesh.get", "args": {"mesh": "g"}}))
        time.sleep(settle)
        replies = []
        while len(replies) < count and socket.poll(10_000):
            replies.append(unpack(socket.recv()))
        return replies
    finally:
        socket.close()


def test_replies_to_a_client_that_reads_late_all_arrive_in_order_or_say_overloaded(small_backlog):
    replies = pipelined(small_backlog, 3000)
    assert [r["id"] for r in replies] == list(range(3000))
    codes = {r["error"]["code"] for r in replies if not r["ok"]}
    assert codes == {"overloaded"}
    first = next(k for k, r in enumerate(replies) if not r["ok"])
    assert first > 10 and all(r["ok"] for r in replies[:first])


def test_replies_within_the_backlog_bound_all_arrive(small_backlog):
    replies = pipelined(small_backlog, 40)
    assert [r["id"] for r in replies] == list(range(40)) and all(r["ok"] for r in replies)


def test_the_gateway_refuses_a_frame_past_the_structure_limits_and_ping_reports_health(small_backlog):
    with small_backlog.client() as c:
        with pytest.raises(RemoteError) as error:
            c.call("mesh.list", keys={str(k): 0 for k in range(100_000)})
        assert error.value.code == "message_too_complex"
        health = c.ping()["engine"]
        assert health["requests"] in ("idle", "busy") and health["jobs"]["killed_running"] == 0


def test_a_job_stuck_in_compiled_code_is_killed_within_a_second_and_frees_its_slot():
    jobs = Jobs(lambda topic, payload: None, Limits(max_jobs=1), workers=1)
    stuck = jobs.submit("stuck", lambda progress, cancelled: time.sleep(4))  # one C call: no interrupt lands
    assert wait_until(lambda: stuck.state == "running", 5)
    jobs.cancel(stuck.id)
    assert wait_until(lambda: stuck.state == "cancelled", 3)
    assert stuck.message.startswith("killed") and stuck.thread.is_alive()
    assert jobs.health()["killed_running"] == 1
    after = jobs.submit("after", lambda progress, cancelled: {"ok": True})  # the slot and the job count are free
    assert wait_until(lambda: after.state == "done", 5)


def test_a_walk_on_a_mesh_with_an_unreferenced_vertex_finishes(tmp_path):
    ctx = local_context(tmp_path)
    V = [[0, 0, 0], [1, 0, 0], [0, 1, 0], [1, 1, 1]]
    ctx.call("mesh.upload", {"mesh": "t", "vertices": V, "faces": [[0, 1, 2]]})
    ctx.call("handle.set", {"mesh": "t", "handle": "a", "vertices": [0]})
    ctx.call("handle.set", {"mesh": "t", "handle": "b", "vertices": [1]})
    walk = {"mesh": "t", "left_foot": "a", "right_foot": "b", "steps": 1}
    with pytest.raises(RiglessError) as error:
        ctx.call("walk", {**walk, "refine": 2})
    assert error.value.code == "refine_no_normal"
    job = ctx.jobs.get(ctx.call("walk", walk)["job"])
    assert wait_until(lambda: job.state not in ("queued", "running"), 60)
    assert job.state == "done" and job.result["quality"]["refine"] == 0


@pytest.mark.parametrize("message, code", [
    ({"id": 1, "cmd": "mesh.list", "args": {str(k): 0 for k in range(1_000_000)}}, "message_too_complex"),
    ({"id": 1, "cmd": "mesh.list", "args": {"x": [[]] * 5_000_000}}, "message_too_complex"),
    ({"id": 1, "cmd": "mesh.list", "args": {"x": [[[]] * 500_000] * 10}}, "message_too_complex"),
    ({"id": 1, "cmd": "handle.set", "args": {"vertices": list(range(10_000_000))}}, "message_too_complex"),
    ({"id": "x" * (50 << 20), "cmd": "ping"}, "bad_message"),
])
def test_cheap_to_send_requests_past_the_structure_limits_are_refused(message, code):
    with pytest.raises(ArgumentError) as error:
        decode_request(msgpack.packb(message))
    assert error.value.code == code


def test_requests_within_the_structure_limits_decode():
    ids = np.arange(500_000).tolist()
    assert decode_request(pack({"id": 1, "cmd": "handle.set", "args": {"vertices": ids}}))[2]["vertices"] == ids


def waiting(progress, cancelled):
    while not cancelled():
        time.sleep(0.01)


def test_a_cancelled_queued_job_reads_cancelled_right_after(server):
    engine, client = server
    running = [engine.ctx.jobs.submit("wait", waiting) for _ in range(2)]  # both worker slots
    queued = engine.ctx.jobs.submit("wait", waiting)
    assert wait_until(lambda: client.call("job.status", job=queued.id)["state"] == "queued", 5)
    assert client.call("job.cancel", job=queued.id)["state"] == "queued"
    assert client.call("job.status", job=queued.id)["state"] == "cancelled"
    for job in running:
        client.call("job.cancel", job=job.id)


def test_a_sheet_folded_flat_has_vertices_without_a_normal():
    from engine.core.geometry.mesh import Mesh
    from engine.server.commands.quality import without_normal

    folded = Mesh(np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0], [0, 1, 0.0]]), np.array([[0, 1, 2], [1, 0, 3]]))
    assert without_normal(folded).tolist() == [0, 1]


def test_ping_reports_an_engine_whose_heartbeat_stopped_or_whose_loop_died():
    from engine.server.gateway import ENGINE_SILENT, engine_health

    beat = {"requests": "busy", "busy_seconds": 3.0}
    assert engine_health(beat, 0.4, 0)["requests"] == "busy"
    assert engine_health(beat, ENGINE_SILENT + 1, 0)["requests"] == "unresponsive"
    assert engine_health({"requests": "dead"}, 0.1, 2) == {"requests": "dead", "heartbeat_age": 0.1,
                                                           "dropped_replies": 2}
    assert engine_health({}, None, 0)["requests"] == "idle"


def test_files_over_max_file_bytes_are_refused_unread(tmp_path):
    ctx = local_context(tmp_path)
    ctx.limits = Limits(max_file_bytes=1 << 20)
    V, F = grid(200)
    lines = [f"v {x} {y} {z}" for x, y, z in V] + [f"f {a + 1} {b + 1} {c + 1}" for a, b, c in F]
    (tmp_path / "big.obj").write_text("\n".join(lines))
    assert (tmp_path / "big.obj").stat().st_size > 1 << 20
    with pytest.raises(RiglessError) as error:
        ctx.call("mesh.load", {"mesh": "big", "path": "big.obj"})
    assert error.value.code == "file_too_large" and error.value.details["limit"] == 1 << 20


def test_the_engine_waits_for_the_gateway_to_reach_its_outbox_not_only_for_ready(tmp_path):
    """``connect`` is asynchronous: a gateway may send ``READY`` before its link from the engine
    is up, and the link's address is removed once the engine stops waiting."""
    from engine.server.gateway import READY, link_socket

    context = zmq.Context()
    inbox, outbox = link_socket(context, zmq.PULL), link_socket(context, zmq.PUSH)
    inbox.bind(f"ipc://{tmp_path}/to_engine")
    outbox.bind(f"ipc://{tmp_path}/from_engine")
    monitor = outbox.get_monitor_socket(zmq.EVENT_ACCEPTED)
    gateway_ctx = zmq.Context()
    late = link_socket(gateway_ctx, zmq.PULL)

    def gateway():
        ready = link_socket(gateway_ctx, zmq.PUSH)
        ready.connect(f"ipc://{tmp_path}/to_engine")
        ready.send(READY)
        time.sleep(0.5)                                   # the other link comes up later
        late.connect(f"ipc://{tmp_path}/from_engine")
        ready.close(2000)

    class Alive:
        def poll(self):
            return None

    thread = threading.Thread(target=gateway)
    start = time.monotonic()
    thread.start()
    try:
        Server._await_gateway(None, inbox, outbox, monitor, Alive())
        assert time.monotonic() - start >= 0.5
        outbox.send(b"heartbeat")
        assert late.poll(2000) and late.recv() == b"heartbeat"
    finally:
        thread.join()
        for socket in (inbox, outbox, late):
            socket.close(0)
        context.term()
        gateway_ctx.term()
