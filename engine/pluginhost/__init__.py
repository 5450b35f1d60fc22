"""The plugin host: what plugins declare (:mod:`~engine.pluginhost.api`), what they see
(:mod:`~engine.pluginhost.views`), how their code runs isolated
(:mod:`~engine.pluginhost.isolation`) and the per-engine :class:`~engine.pluginhost.registry.Registry`.

Named ``pluginhost`` so it does not read as the top-level :mod:`plugins` package, which holds
the plugins that ship with rigless.
"""
