# T-LESS-like PBR scenes of the real T-LESS models: `datagen render --objects tless
# --bop-root DIR --config configs/datagen/tless.yaml` (DIR holds tless/ as unzipped from the
# BOP site: models_cad/ or models/, models_eval/, models_info.json).
# Camera: T-LESS's Primesense CARMINE 1.09 as in BOP's camera_primesense.json, 720 x 540,
# fx 1075.65 px (fy 1073.90: here fy := fx, 0.16 % off, since Mitsuba's pinhole has square
# pixels), principal point at the centre (360, 270). fx is given at 640 px width, as every
# datagen config: 1075.65 x 640 / 720 = 956.13. For the exact file use
# --set camera.bop_camera=DIR/tless/camera_primesense.json instead.
# Distances: the camera-object range of T-LESS's test images (BOP: 650-940 mm). Objects:
# the models are in mm (as BOP's); several instances of one part per scene, as in T-LESS.
images_per_scene: 25
camera: {width: 720, height: 540, fx: 956.13, distance: [650, 940], elevation: [20, 85], inplane: [-30, 30]}
objects: {per_scene: [6, 12], max_instances: 3, distractors: [0, 3], area_radius: 250.0}
lights: {area_lights: [1, 3], area_radiance: [10, 60], env_radiance: [0.1, 0.8]}
room: {texture_size: 256}
render: {spp: 4, sampler: multijitter, denoise: true, denoise_quality: high, max_depth: 6}
labels: {primitives: true, depth_exr: true, depth_scale: 0.1, rgb_format: jpg}
