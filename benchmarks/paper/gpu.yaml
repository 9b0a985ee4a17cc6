# The paper's analyses on a CUDA machine (model train/predict pick the GPU with --device auto):
# the paper's network width (configs/model/default.yaml: width 64, code 128, adversarial term),
# 640 x 480 images at 64 spp (datagen default), 5000 training images, 8 scans of 30 frames.
# Rendering picks cuda_ad_rgb on a GPU (render.variant: auto).
# Not run in this repository's sessions (no GPU was lent); expect hours.
objects: [10, 5]
train: {datagen: configs/datagen/default.yaml, scenes: 200, seed: 0}
scans: {datagen: configs/datagen/default.yaml, scenes: 8, frames: 30, seed: 1000}
model: {config: configs/model/default.yaml, detections: segnet, sigma_o: .inf, sigma_icp: 0.4}
slam: configs/slam/default.yaml
evaluate: {metrics: "bop,add,auc", workers: 8}
