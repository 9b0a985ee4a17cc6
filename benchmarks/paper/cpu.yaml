# The paper's analyses on this 2-core CPU at the demo's scale (configs/demo/default.yaml, the
# same fields), so `--out out/demo` reuses a finished `make demo` and adds only the analyses:
# objects 10 l_bracket (asymmetric) and 5 hex_nut (6-fold symmetric), 200 training images,
# 30 epochs of the tiny network, 2 scans x 12 frames. Format: configs/demo/*.yaml.
# sigma_o .inf: the main stages use every axis; run.py adds the valid-axis runs.
objects: [10, 5]
train: {datagen: configs/datagen/demo-train.yaml, scenes: 40, seed: 0}
scans: {datagen: configs/datagen/demo-train.yaml, scenes: 2, frames: 12, seed: 1000}
model: {config: configs/model/tiny.yaml, epochs: 30, detections: gt, sigma_o: .inf, sigma_icp: .inf}
slam: configs/slam/default.yaml
evaluate: {metrics: "bop,add,auc", workers: 1}
