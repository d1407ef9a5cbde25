"""Stability studies of the walker (thesis chapter 4, sections 5.5-5.6), offline.

Each study starts from a recorded trial (its trial metadata seeds it) or from a parameter file + initial
condition. One subpackage per study, one command-line module per study in ``cli/``:

* ``cycle``        - the limit cycle by Newton shooting on the heel-strike Poincare map, Floquet multipliers
* ``continuation`` - following the gait while one parameter moves (5.2)
* ``lyapunov``     - Benettin's Lyapunov spectrum (4.2) with checkpoints
* ``basin``        - basins of attraction by the BoA edge algorithm (4.3) and by grid search, the walker's
                     oracle on a Poincare section (``basin.poi``, ``basin.saddle``) and the sweep (``basin.study``)
* ``momentum``     - angular momentum and ground-reaction torque over a step (5.6)
* ``measured``     - data-driven stability of a measured trial (return maps, Rosenstein)
* ``cli``          - ``walker-stability`` (``ros2 run walker_analysis stability``), a module per study

Shared by the studies: ``seed`` (walker parameters, model and a state on the gait from a bag or files),
``variational`` (the HC model's state + variational equations along a trajectory), ``runner`` (independent
evaluations on a local process pool or a Dask cluster, stored as they finish so a study resumes) and
``errors`` (``WalkerStabilityError``, the one base of the studies' errors).
"""
