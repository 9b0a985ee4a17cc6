"""Object-SLAM refinement of single-view poses (PrimA6D++ Sec. III-C) with gtsam.

Modules (the Panda kinematics live in ``robot.kinematics``): ``config`` (YAML config),
``forms`` (factor form per object from its symmetries), ``association`` (landmarks of
measurements), ``graph`` (factors, iSAM2 and batch solvers), ``solve`` (one sequence in
memory), ``refine`` (dataset and results files), ``simulate`` (simulated scans),
``metrics`` (symmetry-aware errors, jitter), ``cli`` (the ``slam`` command).
"""
