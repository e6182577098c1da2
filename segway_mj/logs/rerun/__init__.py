"""Rerun: a run as a recording (live in a viewer or in an .rrd file) with a default layout.

Its modules, imported where they are used (this package imports none, so that naming it
loads no viewer): :mod:`~segway_mj.logs.rerun.viewer` (finding or starting a viewer),
:mod:`~segway_mj.logs.rerun.layout` (panels, blueprint, styling),
:mod:`~segway_mj.logs.rerun.scene` (the Segway and its world) and
:mod:`~segway_mj.logs.rerun.sink` (:class:`~segway_mj.logs.rerun.sink.RerunSink`).
"""

import os

# Rerun's Rust core prints its own lines on stderr when a file write or a stream fails; the
# sink reports each failure once, as a warning of its own. The filter is read once, when
# rerun is first imported: it is set here, before a module of this package imports rerun; a
# RUST_LOG the user set wins.
os.environ.setdefault("RUST_LOG", "off")
