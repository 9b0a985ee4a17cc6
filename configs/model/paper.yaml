# The published PrimA6D++ settings (RA-L 2022): Adam (betas 0.9/0.999, lr 1e-4), batch 100,
# 220 epochs on 64x64 crops; the segmentation network 50 epochs, batch 10, at 640x480.
# Symmetric objects keep their GT poses' targets (symmetry: raw): the per-axis sigma is the
# paper's answer to their ambiguity.
data: {crop_size: 64, box_scale: 1.2, shift: 0.1, zoom: 0.15, augment: configs/augment/paper.yaml, symmetry: raw}
net: {width: 64, code_dim: 128}
train: {epochs: 220, batch_size: 100, lr: 1.0e-4, betas: [0.9, 0.999], lambda_rec: 1.0, lambda_adv: 0.01, lambda_kp: 0.1}
seg: {epochs: 50, batch_size: 10, lr: 1.0e-4, width: 640, height: 480, net_width: 64}
