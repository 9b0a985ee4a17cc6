# slam refine defaults (the values of slam.config.SlamConfig); mm and degrees.
solver:
  mode: isam2                 # isam2 (one update per frame) | batch (Levenberg-Marquardt)
  chain_sigma: 1.0e4          # structural factor C_{t-1} -> C_t (rad, mm; no information); 0 = none
  isam2: {relinearize_rot_deg: 0.5, relinearize_trans_mm: 2.0, relinearize_skip: 10,
          final_updates: 5, final_scale: 0.001}
  batch: {max_iterations: 100, relative_error_tol: 1.0e-10, absolute_error_tol: 1.0e-10}
robust: {kernel: cauchy, k: 3.0}  # none | huber | cauchy; k in sigmas of the whitened residual
camera:                         # factor B -> C_t
  noise: fk                     # fk: joint noise through the FK Jacobian + floor | fixed
  joint_sigma_deg: 0.02
  floor_rot_deg: 0.01
  floor_trans_mm: 0.1
  rot_sigma_deg: 0.1            # fixed mode, and cameras from scene_camera.json
  trans_sigma_mm: 1.0
base_prior: {rot_sigma_deg: 1.0e-4, trans_sigma_mm: 1.0e-3}
objects:                        # factor C_t -> O_k: weight * s * diag(rot^2, trans^2), s = ||sigma_valid||
  rot_sigma_deg: 3.0
  trans_sigma_mm: 6.0
  range_ratio: 30.0             # trans sigma along the line of sight / across it for PnP (RGB) poses; poses
                                # refined on depth (sidecar depth_refined) get 1. 1 everywhere = the paper's
  weight: 1.0
  default_sigma_norm: 1.0       # s without an uncertainty sidecar
  drop_no_valid_axis: true
  min_score: 0.0
symmetry:
  discrete: axis                # cyclic discrete symmetries: axis (two-point form) | snap (pose)
  axis_point: 0.5               # O_ka at axis_point * diameter from O_kc
  from_uncertainty: false       # axis form for objects whose estimates mostly have one valid axis
  uncertainty_fraction: 0.5
association: {gate: 0.5}        # join a landmark within gate * diameter, else a new landmark
output: {min_observations: 1, per_frame: all}  # per_frame: all | observed
