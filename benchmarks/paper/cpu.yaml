# The paper's analyses on this 2-core CPU at the demo's scale: the fields of
# configs/demo/default.yaml, so `--out out/demo` reuses a finished `make demo` and adds only the
# analyses. Objects 10 l_bracket (asymmetric) and 5 hex_nut (6-fold symmetric), the CPU recipe
# (configs/model/cpu.yaml, 10 epochs per object, one start), 2 scans x 12 frames; sigma_o calibrated on
# 20 held-out path-traced scenes (the demo also runs every axis; run.py adds the paper's
# 0.4 and the median).
# Format: configs/demo/*.yaml.
objects: [10, 5]
train: {datagen: configs/datagen/demo-train.yaml, scenes: 80, seed: 0}
calibration: {datagen: configs/datagen/demo-train.yaml, scenes: 20, seed: 2000}
scans: {datagen: configs/datagen/demo-train.yaml, scenes: 2, frames: 12, seed: 1000}
model: {config: configs/model/cpu.yaml, epochs: 10, set: ["train.sigma_fit.crops=1536", "train.sigma_fit.epochs=20", "train.starts=1"],
        detections: gt, sigma_o: null, sigma_icp: .inf}
slam: configs/slam/default.yaml
evaluate: {metrics: "bop,add,auc", workers: 1}
