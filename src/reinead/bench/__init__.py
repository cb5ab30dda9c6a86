"""Benchmarks that print figures: `reinead bench render | defender | attacks | training | scale | memory`.

Speed targets live here, not in the tests: a benchmark reports medians of repeated runs
measured in one process, and the ratio of two costs measured side by side. `timing` times,
`render` the renderer against raw ray casting, `models` the defender's, the attacks' and the
training's steps and their data-parallel scaling, `memory` the world's caches.
"""
