"""What a compiled run is made of, below the stages that fill it in: the workspace's header
slots (:mod:`~segway_mj.pipeline.slots`), the description of a stage and of the pipeline of
stages (:mod:`~segway_mj.pipeline.stage`), and MuJoCo's C API as compiled code calls it
(:mod:`~segway_mj.pipeline.mjapi`). The stages (sensing, estimation, actuation, the 3D
world) build on these; the kernel (:mod:`segway_mj.native`) composes them."""
