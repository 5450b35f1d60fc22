"""Twenty thousand mutated requests in-process: every bad value anywhere in args gets a coded error."""

import collections
import logging
import time
import warnings

import msgpack

from engine.server.requests import answer
from engine.wire.codec import unpack
from tests.server.fuzzing import engine_context, requests, reset

MESSAGES = 20_000
SEED = 15
#: Seconds the whole run may take (about 60 on a busy 2-core machine).
BUDGET = 400


def test_twenty_thousand_mutated_requests_never_get_internal_error(tmp_path):
    ctx = engine_context(tmp_path)
    internal = collections.Counter()
    start = time.monotonic()
    logging.disable(logging.CRITICAL)
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", RuntimeWarning)
            for i, (cmd, args) in enumerate(requests(SEED, MESSAGES, ctx.finished_job)):
                if i % 500 == 0:
                    reset(ctx)
                reply = unpack(answer(ctx, msgpack.packb({"id": i, "cmd": cmd, "args": args}, use_bin_type=True)))
                assert reply["id"] == i
                if not reply["ok"] and reply["error"]["code"] == "internal_error":
                    internal[(cmd, reply["error"]["message"][:80])] += 1
                assert time.monotonic() - start < BUDGET, f"fuzzing stalled at message {i} ({cmd})"
    finally:
        logging.disable(logging.NOTSET)
    assert not internal, internal.most_common(10)
