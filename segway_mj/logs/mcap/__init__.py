"""The MCAP log of a run: topic ``/segway/state``, protobuf with its schema embedded.

Its modules, imported where they are used (this package imports none, so that naming it
loads no encoder): :mod:`~segway_mj.logs.mcap.schema` (topics, schemas, the rows'
encoding), :mod:`~segway_mj.logs.mcap.scene` (the shapes of ``/scene``),
:mod:`~segway_mj.logs.mcap.frames` (``/tf`` and the scene's changes),
:mod:`~segway_mj.logs.mcap.logfile` (the file as Foxglove's SDK writes it),
:mod:`~segway_mj.logs.mcap.writer` (the writer process), :mod:`~segway_mj.logs.mcap.sink`
(:class:`~segway_mj.logs.mcap.sink.McapSink`, what a run writes into) and
:mod:`~segway_mj.logs.mcap.read` (``read_log``, ``read_signals``, ``recover``).
"""
