"""The run folder, written so that a fault loses as little as possible.

- :mod:`armservo.sim.run_folder`: :class:`RunFolder`, one run, one folder, and its
  safety checks (what may be emptied, what is refused);
- :mod:`armservo.sim.summary_file`: ``summary.json``, written atomically, provisional
  first and never missing once begun (:func:`finite_summary`);
- :mod:`armservo.sim.signals`: ``signals/``, the log in chunks (:class:`ChunkWriter`),
  and :func:`load_signals`;
- :mod:`armservo.sim.files`: the atomic write and an ``OSError`` in words.

This module hands their names on, as they were imported before the split.
"""

from __future__ import annotations

from armservo.sim.run_folder import ARTIFACTS, RunFolder
from armservo.sim.signals import ChunkWriter, iter_chunks, kept_ticks, load_signals
from armservo.sim.summary_file import SUMMARY_RESERVE, finite_summary

__all__ = ["RunFolder", "ChunkWriter", "load_signals", "iter_chunks", "kept_ticks",
           "finite_summary", "SUMMARY_RESERVE", "ARTIFACTS"]
