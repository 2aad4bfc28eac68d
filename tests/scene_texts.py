"""Scene texts shared by the tests (imported, not collected)."""

# Two holonomic agents, 2 m apart, driving 3 m in parallel: valid, safe, arrives.
GOOD = """
name = "two"
duration = 1.0
[controller]
safety_distance = 0.5
[[agents]]
start = [0.0, 0.0]
goal = [3.0, 0.0]
[[agents]]
start = [0.0, 2.0]
goal = [3.0, 2.0]
"""
