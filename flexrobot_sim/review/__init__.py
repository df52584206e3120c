"""Visual review in rerun (`flexrobot review`, `--rerun` live streaming).

Modules: reader (run MCAP -> arrays), run_view (a run: time series, overview), shape3d (the deformed
robot in 3D via the simulator's model), fatigue_panel (Algorithm 2 panels), study_view (a study
directory), blueprint (viewer layouts), live (LiveLogger / LiveStudyLogger), sinks (files, viewers,
merging), plot2d (x-y plots in 2D views), review (the command without its parser), cli.
Nothing heavy is imported here, so `flexrobot --help` stays quick.
"""
