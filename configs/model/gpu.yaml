# The CPU recipe (configs/model/cpu.yaml, docs/model.md "The CPU recipe") at the scale of one
# GPU: the paper's network widths, batches of 128, 12 processes rendering crops on the fly
# (a 16-core GPU machine), 20 epochs of 12800 crops per object. The same choices as cpu.yaml,
# so that a GPU run measures what scale adds. Checked by tests/model/test_gpu.py (marked gpu)
# and benchmarks/device_check.sh.
data:
  crop_size: 64
  box_scale: 1.2
  augment: configs/augment/default.yaml
  workers: 12
  source: online
  online: {rotation: stable, elevation: [30, 85], distance: [350, 700], backgrounds: [textures, dataset],
           epoch_size: 12800}
net: {width: 64, code_dim: 128, skips: true, detach_primitives: true, sigma_input: primitives}
train: {epochs: 20, batch_size: 128, lr: 2.0e-3, lr_schedule: cosine, rec_loss: bce, rec_fg_weight: 10,
        lambda_rec: 100, lambda_adv: 0.0, lambda_kp: 0.1, kp_beta: 1.0, teacher_forcing: 0.5,
        sigma_on_forced: false, sigma_fit: {crops: 6144, epochs: 30, batch_size: 64}, calibrate: 512,
        calibrate_on: dataset}
seg: {epochs: 20, batch_size: 10, lr: 1.0e-4, width: 640, height: 480, net_width: 64}
