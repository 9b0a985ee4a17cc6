# Training images for the demo's pose networks on a 2-core machine: 320 x 240 at 16 spp,
# the LM-O field of view (fx 572.4 at 640 px), cameras close enough for ~40-80 px objects.
# 4-7 instances per scene of the demo's 2 objects: up to 7 of one id.
images_per_scene: 5
camera: {width: 320, height: 240, fx: 572.4, distance: [350, 700], elevation: [25, 80]}
objects: {per_scene: [4, 7], max_instances: 7, distractors: [0, 2]}
room: {texture_size: 128}
# Raw independent sampling, the environment light-sampled: the settings the demo's and the
# benchmarks' tables were measured with (the defaults would render these ~4x faster and
# cleaner; switch with the next rerun of those tables).
render: {spp: 16, sampler: independent, denoise: false, env_sampling_weight: 1.0, max_depth: 4, rr_depth: 2}
