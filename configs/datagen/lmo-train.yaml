# Synthetic training images of the real LM-O models for the sim-to-real check
# (benchmarks/lmo_real.py): LM-O's field of view (fx 572.4 at 640 px) and distances
# (its test GT: 0.7-1.2 m, median 0.93 m), rendered at 320 x 240 since crops are 64 px.
images_per_scene: 5
camera: {width: 320, height: 240, fx: 572.4, distance: [650, 1150], elevation: [15, 70]}
objects: {per_scene: [4, 7], max_instances: 1, distractors: [0, 2], area_radius: 260.0}
room: {texture_size: 128}
# Raw independent sampling, the environment light-sampled: the settings the demo's and the
# benchmarks' tables were measured with (the defaults would render these ~4x faster and
# cleaner; switch with the next rerun of those tables).
render: {spp: 16, sampler: independent, denoise: false, env_sampling_weight: 1.0, max_depth: 4, rr_depth: 2}
