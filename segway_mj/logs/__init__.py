"""The logs of a run: its MCAP file (:mod:`segway_mj.logs.mcap`), its Rerun recording
(:mod:`segway_mj.logs.rerun`) and what both draw of a 3D run (:mod:`segway_mj.logs.draw`).

Nothing is imported here: the sinks' encoders and viewers load only when a run logs.
"""
