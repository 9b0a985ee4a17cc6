# BOP-PBR-like scenes at 640 x 480: 4 spp of the multi-jittered sampler, denoised (OIDN).
# benchmarks/results/datagen_quality.md: 41.7 dB against the converged render in 3.2 s per
# image with labels on 2 cores, where raw independent 64 spp gave 34.9 dB in 15.9 s.
images_per_scene: 25
camera: {width: 640, height: 480, fx: 572.4, distance: [400, 900], elevation: [20, 80], inplane: [-30, 30]}
objects: {per_scene: [4, 10], max_instances: 2, distractors: [0, 3]}
lights: {area_lights: [1, 3], area_radiance: [10, 60], env_radiance: [0.1, 0.8]}
room: {texture_size: 256}
render: {spp: 4, sampler: multijitter, denoise: true, denoise_quality: high, max_depth: 6}
labels: {primitives: true, depth_exr: true, depth_scale: 0.1, rgb_format: jpg}
