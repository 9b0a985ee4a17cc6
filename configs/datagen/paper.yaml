# The scale of PrimA6D++: 100K synthetic images per object with paired x/y/z primitives
# (e.g. --scenes 4000 with 25 images per scene per object set). Camera and composition as
# in the BOP PBR training sets; 64 spp (1 to 4 s per image in BlenderProc on a GPU), denoised
# as BlenderProc denoises (46.8 dB in 20.3 s per image on 2 cores: datagen_quality.md).
images_per_scene: 25
camera: {width: 640, height: 480, fx: 572.4, distance: [350, 1000], elevation: [10, 85], inplane: [-45, 45]}
objects: {per_scene: [5, 12], max_instances: 3, distractors: [1, 4]}
lights: {area_lights: [1, 4], area_radiance: [2, 30], env_radiance: [0.02, 0.8]}
room: {texture_size: 512}
render: {spp: 64, sampler: multijitter, denoise: true, max_depth: 8}
labels: {primitives: true, depth_exr: true, depth_scale: 0.1, rgb_format: jpg}
