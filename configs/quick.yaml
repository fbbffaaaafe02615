# Quick CPU run: about ten minutes on a 2-core CPU, clip generation included,
# then the best model is scored on 1,024 clips of the synthetic test split.
#   time python train.py --config configs/quick.yaml      (writes runs/quick/)
# The clip generator (35-50 ms per clip per core) is the bottleneck, so the
# model is a small batch-normalised CNN (thermalsynth_torch.train.small_cnn)
# that learns from a few thousand clips; AlexNet and ResNet-18 at lr 1e-3..1e-2
# were still at chance after 4,800. Few, long epochs: every epoch restarts the
# loader workers (a few seconds each). Scene, shader and motions are the
# defaults (people are faint at the paper's shader gain 0.05, level 20).
train:
  model: thermalsynth_torch.train:small_cnn
  lr: 0.005
  momentum: 0.9
  weight_decay: 0.0
  batch_size: 32
  epochs: 5
  val_size: 512
  test_size: 1024
  num_workers: 2
  device: auto
  out_dir: runs/quick
  log_every: 10
dataset:
  epoch_size: 3200
