# The CPU recipe (docs/model.md, "The CPU recipe", with the measurement behind each choice):
# crops rendered on the fly (a new pose every crop, resting poses seen from above as in the
# robot scans), U-Net skips into the primitive decoder, a foreground-weighted binary
# cross-entropy instead of L_R, the keypoint net trained on GT primitives half the time and
# cut from the primitive net's gradient, a cosine learning rate, a sigma head that reads the
# predicted primitives (SigmaNet), fit again on the frozen network after the last epoch,
# half of every batch cropped from the training split's path-traced images (data.source mix:
# online renders alone left a 4x gap between the net's error on its own renders and on
# path-traced crops), sigma_o calibrated after that on a held-out split (val_pbr: `datagen
# render --split val_pbr`; the training split's images are training crops here), and the
# seed chosen among 3 short starts of 15 % of the schedule by the keypoint error of their last
# epochs' batches (the seed moved RGB AR 0.13-0.36; the starts add 30 % to the training time).
# ~0.4 s per step of 32 crops on 2 cores.
data:
  crop_size: 64
  box_scale: 1.2
  augment: configs/augment/default.yaml
  workers: 0          # on 2 cores a worker process is no faster (it takes the trainer's core)
  source: mix
  mix: 0.5            # the online fraction of each batch
  online: {rotation: stable, elevation: [30, 85], distance: [350, 700], backgrounds: [textures, dataset],
           epoch_size: 1600}
net: {width: 16, code_dim: 64, skips: true, detach_primitives: true, sigma_input: primitives}
train: {epochs: 70, batch_size: 32, lr: 2.0e-3, lr_schedule: cosine, rec_loss: bce, rec_fg_weight: 10,
        lambda_rec: 100, lambda_adv: 0.0, lambda_kp: 0.1, kp_beta: 1.0, teacher_forcing: 0.5,
        sigma_on_forced: false, sigma_fit: {crops: 3072, epochs: 30}, calibrate: 256,
        calibrate_on: dataset,
        calibrate_split: val_pbr, starts: 3, start_fraction: 0.15}
seg: {epochs: 8, batch_size: 8, lr: 1.0e-3, width: 320, height: 256, net_width: 16, min_area: 20}
