# Paper protocol (ThermalSynth 3.5, 4.3) with ResNet-18: SGD, learning rate 1e-3,
# batch 32, 20 epochs of 138,000 clips (69,000 per class), the best of 20
# validations on 34,596 fixed synthetic clips kept. Momentum and weight decay are
# not stated in the paper: momentum 0.9 (PyTorch tutorials' choice), no decay.
# Everything else takes the built-in defaults (the paper's scene, shader G = 0.05,
# L = 20, 1 FPS backgrounds, no sensor model; configs/default.yaml adds the
# real-footage stand-in on top of them). Run: python train.py --config configs/paper_resnet18.yaml
# (installed from a wheel: thermalsynth-train --config paper_resnet18)
train:
  model: resnet18
  lr: 0.001
  momentum: 0.9
  weight_decay: 0.0
  batch_size: 32
  epochs: 20
  val_size: 34596
  test_size: 2000
  num_workers: 8             # loader workers rendering clips: about one per free CPU core
  device: auto
  out_dir: runs/paper_resnet18
dataset:
  epoch_size: 138000
