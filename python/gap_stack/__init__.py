"""gap_stack: reading gap-stack's data from Python (docs/python.md).

- gap_stack.log: a pure-Python reader of LCM log files (lcm-logger / gap-record), with the
  hostile-input rules of the C++ reader (trainer/src/lcm_log.cpp); decodes our message types
  through the Python types the build generates (build/python/gap, target gap_lcmtypes_python).
- gap_stack.dataset: a numpy.memmap reader of gap datasets (docs/dataset-format.md).
- gap_stack.export: readers of `gap-train export` output (npz, LeRobot-style).

Needs numpy (python3-numpy) only; the log reader needs nothing beyond the standard library.
"""

__all__ = ["log", "dataset", "export"]
