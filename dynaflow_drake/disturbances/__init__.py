"""Disturbance kinds, one module each (config, check, draw, effect, attach point), listed in registry.KINDS."""
