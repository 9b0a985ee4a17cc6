"""The robot below ``datagen`` and ``slam``: a Franka Emika Panda with a camera on its flange.

Modules: ``kinematics`` (Panda FK, IK, Jacobians, covariances, joint-space smoothing) and
``scan`` (the hand-eye transform and the scan planner: viewpoints around a target, IK and
a smooth joint trajectory). Imports only numpy, scipy and ``evaluation.geometry``, never
``datagen`` or ``slam``. Units: mm and rad.
"""
