# benchmarks/learning.py at GPU scale (benchmarks/device_check.sh): configs/model/gpu.yaml on
# objects 10 and 5, the same backgrounds and unseen robot scans as benchmarks/learning.yaml.
objects: [10, 5]
train: {datagen: configs/datagen/demo-train.yaml, scenes: 8, seed: 0}
scans: {datagen: configs/datagen/demo-train.yaml, scenes: 8, frames: 12, seed: 1000}
model: {config: configs/model/gpu.yaml, detections: gt, sigma_o: null, sigma_icp: .inf}
slam: configs/slam/default.yaml
evaluate: {metrics: "bop,add,auc", workers: 8}
