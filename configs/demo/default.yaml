# prima6d demo on a 2-core CPU in under 20 minutes: 2 built-in objects (10 l_bracket, asymmetric;
# 5 hex_nut, 6-fold symmetric), small 320 x 240 renders, the tiny pose network (30 epochs).
# sigma_o / sigma_icp inf: every axis is used and ICP always runs, since a network trained for
# minutes has sigmas far above the paper's 0.4 (mean squared crop-px error, ~1-100 here), which
# would keep no axis; `evaluate calibration` (stage 12) sweeps sigma_o.
objects: [10, 5]
train: {datagen: configs/datagen/demo-train.yaml, scenes: 40, seed: 0}
scans: {datagen: configs/datagen/demo-train.yaml, scenes: 2, frames: 12, seed: 1000}
model: {config: configs/model/tiny.yaml, epochs: 30, detections: gt, sigma_o: .inf, sigma_icp: .inf}
slam: configs/slam/default.yaml
evaluate: {metrics: "bop,add,auc", workers: 1}
