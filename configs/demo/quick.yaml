# Every stage of the demo on a few tiny images (CI): a check that the chain runs, not a result.
objects: [10, 5]
train: {datagen: configs/datagen/demo-train.yaml, scenes: 2, images_per_scene: 3, seed: 0}
scans: {datagen: configs/datagen/demo-train.yaml, scenes: 1, frames: 4, seed: 1000}
# sigma_o chosen again on 2 held-out images (their render and model calibrate run)
calibration: {datagen: configs/datagen/demo-train.yaml, scenes: 1, images_per_scene: 2, seed: 2000, crops: 8}
# sigma_o 1e9 (every axis valid, but not infinite): the every-axis stages run too
model: {config: configs/model/tiny.yaml, epochs: 1, detections: gt, sigma_o: 1.0e+9, sigma_icp: .inf}
slam: configs/slam/default.yaml
evaluate: {metrics: "bop,add,auc", workers: 1}
width: 160
height: 120
spp: 4
