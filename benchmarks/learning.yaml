# benchmarks/learning.py: the CPU recipe (configs/model/cpu.yaml) on objects 10 (l_bracket,
# asymmetric) and 5 (hex_nut, 6-fold symmetric), 30 min of training of the chosen seed each
# on 2 cores (the cosine schedule runs over the time budget, train.max_minutes), after 3
# short starts of 15 % of it (cpu.yaml's train.starts): 39 min of training per object, where
# the issue allows 60 (the sigma fit and the calibration come after). Half of each batch is
# cropped from the 80 path-traced training scenes (400 images, cpu.yaml's data.source mix),
# tested on rendered robot scans that training never sees. Format: configs/demo/*.yaml.
objects: [10, 5]
train: {datagen: configs/datagen/demo-train.yaml, scenes: 80, seed: 0}
# 8 scans: 20 and 26 placements of the two objects (2 scans held 3 of the l_bracket, too
# few to measure a bar: their AR was 0.490 where all 8 give 0.285)
scans: {datagen: configs/datagen/demo-train.yaml, scenes: 8, frames: 12, seed: 1000}
# sigma_o calibrated after training on 40 held-out path-traced scenes (200 images, never a
# training crop or background patch), at most 512 instances per object: 117 hex-nut
# instances could not tell its every-axis score (0.310) from its best threshold's (0.308)
calibration: {datagen: configs/datagen/demo-train.yaml, scenes: 40, seed: 2000, crops: 512}
model: {config: configs/model/cpu.yaml, epochs: 1000, set: [train.max_minutes=30], detections: gt, sigma_o: null,
        sigma_icp: .inf}
slam: configs/slam/default.yaml
evaluate: {metrics: "bop,add,auc", workers: 1}
