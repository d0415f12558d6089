"""Bundled systems, one module per system; each defines ``build(**options) -> certq.Model``."""
