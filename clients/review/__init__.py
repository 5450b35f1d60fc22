"""``rigless review``: a review page in the browser, served on loopback by a thin client of the engine.

:mod:`clients.review.server` is the HTTP server (standard library only) and a small JSON API
that proxies protocol calls through :class:`clients.python.client.Client`; ``static/`` holds
the page, whose viewer is three.js from npm (installed by ``scripts/setup.sh`` into
``out/review/``, served from there, so the page asks nothing off the machine). See
``docs/review.md``.
"""
