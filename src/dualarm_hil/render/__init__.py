"""Pictures of a run: initial.png, final.png and an animation, rendered headless from its trajectories.

`launch.render_run` is the entry point (the run-folder writer and `dualarm-hil render` call it); it starts
`worker` processes, which draw the model of `dualarm_hil.plant.visuals` in the poses `scene` reads from the
run folder (`frames`) and write the files (`encode`). Below `dualarm_hil.system`, beside `dualarm_hil.nodes`.
"""
