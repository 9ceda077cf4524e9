"""Rerun recordings of a run (docs/recording.md, "Recording"): an edge package, the only one that imports rerun.

It may import :mod:`common.errors`, :mod:`common.model` and :mod:`common.contract`; never zenoh
(:mod:`common.net` is the other edge, at the same layer).

Each process of a run owns one :class:`~common.recording.recorder.Recorder`, which streams what that
process knows into its own ``.rrd`` file (no whole-run buffer: memory stays
bounded), under the run's shared recording id, so that the viewer, or
:func:`~common.recording.files.merge_recordings`, makes all parts one recording.

- :mod:`common.recording.recorder`: the :class:`Recorder`, one call and a flush per step (rows buffered,
  a journal write per step, columns to rerun every 128 steps; a member of `mts run`: the journal only);
- :mod:`common.recording.journal`: journals turned into rerun data at the merge (a member's whole
  part, a killed process's last steps);
- :mod:`common.recording.layout`: what is drawn where (entity paths, colours, the belief's
  log scale, the legend, the default blueprint);
- :mod:`common.recording.files`: part files, their merge, and the rerun CLI;
- :mod:`common.recording.sdk`: rerun itself, imported once, on first use, with its footer warning silenced.

Log from one thread only: ``set_time`` is thread-local in rerun.
"""
