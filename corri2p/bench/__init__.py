"""The benchmark harness (the main job behind benchmark/run.py)."""
