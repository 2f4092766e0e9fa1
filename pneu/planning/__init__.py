"""Planning client: object -> layers -> grid points -> sub-paths -> linked layer paths -> job (thesis ch. 3).

- inputs.py: what ``pneuctl plan`` reads (sample:NAME, .stl via slicer.py, .csv via points_csv.py, G-code);
- grid.py: layers of grid points (3.1); objects.py / samples.py: the thesis' sample objects (6.1.3-6.1.5);
- dfs.py: modified-DFS (3.2.1); ga.py: modified-GA (3.2.2) -- ``--optimizer thesis``;
- runs.py + walk.py + polish.py: the default optimizer (``--optimizer best``);
- planner.py: layer-to-layer cascade (3.3) into a pneu.job.Job; validate.py: the planner's promises;
- lines.py: the designed line trajectories (6.1.1-6.1.2); progress.py: the CLI's progress bar.
"""
