"""Small case files as text, for the tests and the benchmarks that need a case of their own."""

__all__ = ["ONE_STATE_CASE"]

ONE_STATE_CASE = """name: one-state
kind: discrete
states: [x]
input: u
parameters:
  a: {value: 0.5}
  b: {value: 2.0, unknown: true}
dynamics:
  x: a*x + b*u
output: x
tracking:
  poles: [0.2]
lyapunov:
  Q: 1
"""
"""A one-state linear discrete case (x+ = a x + b u, b unknown, g = 1): the start-up measurements' case."""
