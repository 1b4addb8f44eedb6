"""Robust loop selection for any 2-D pose graph (``deformap solve``, docs/solve.md).

A g2o graph is read as one trusted odometry chain (edges between consecutive ids) and candidate
loops (every other edge); a registered method decides which loops to trust and solves the graph.
Layers, bottom up: :mod:`.graph` (the graph as arrays), :mod:`.cycles` (cycle tests against the
odometry), :mod:`.factors` (the gtsam graph, built in one place), :mod:`.methods` (the registry),
:mod:`.outliers` (the benchmark's false-loop generator), :mod:`.files` (reading and writing).
"""
