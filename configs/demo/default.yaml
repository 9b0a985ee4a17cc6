# prima6d demo on a 2-core CPU in under 20 minutes: 2 built-in objects (10 l_bracket, asymmetric;
# 5 hex_nut, 6-fold symmetric), small 320 x 240 renders, the CPU recipe (configs/model/cpu.yaml:
# half of each batch rendered on the fly, half cropped from the 80 path-traced training scenes,
# the sigma head fit after training, sigma_o calibrated on 20 held-out path-traced scenes and
# stored with the weights) for 10 epochs per object instead of its 70, one start instead of 3
# (15 % of 10 epochs is too short for seeds to part), and the sigma fit on 1536 crops for 20
# passes instead of 3072 for 30 (benchmarks/learning.py trains the full recipe).
# sigma_icp inf: ICP refines every RGB-D estimate.
objects: [10, 5]
train: {datagen: configs/datagen/demo-train.yaml, scenes: 80, seed: 0}
calibration: {datagen: configs/datagen/demo-train.yaml, scenes: 20, seed: 2000}
scans: {datagen: configs/datagen/demo-train.yaml, scenes: 2, frames: 12, seed: 1000}
model: {config: configs/model/cpu.yaml, epochs: 10, set: ["train.sigma_fit.crops=1536", "train.sigma_fit.epochs=20", "train.starts=1"],
        detections: gt, sigma_o: null, sigma_icp: .inf}
slam: configs/slam/default.yaml
evaluate: {metrics: "bop,add,auc", workers: 1}
