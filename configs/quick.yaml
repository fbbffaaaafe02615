# Quick CPU run: 17.9 minutes on an idle 2-core AMD EPYC with AVX-512
# (2026-12-24, this stop's channels_last and one training thread; 20.9
# before them, with the fall map's head; 19.5 before the fall map; 15.7 for the
# recipe before that, 10,000 fresh clips an epoch with 4 replays; that recipe
# took 34-42 minutes on the AVX2 machines of earlier sessions), clip
# generation and scoring included: at the end the last epoch's model
# (train.test_checkpoint: last) is scored on 2,000 clips of the synthetic test
# split.
#   time python train.py --config configs/quick.yaml      (writes runs/quick/)
#   thermalsynth-train --config quick                     (the same, installed from a wheel)
# Scene, post-processing and motions are the paper's; the appearance and the
# camera are those of configs/default.yaml, the real-footage stand-in (shader
# gain calibrated against real pedestrians, per-clip contrast spread, 25 FPS
# water, the sensor model): see the sections at the end of this file. The
# model is trained on the embedded procedural backgrounds only; at the end it
# is also scored on the synthetic test split composited onto the real LTD
# frames of ../shared/data/ltd (eval.real_backgrounds; skipped with a warning
# where that folder does not exist). What differs from the paper's protocol:
# * the clip generator limits training, so each epoch's 15,000 fresh clips are
#   trained on as they arrive and kept in memory (960 MB of uint8 clips), and
#   after each fresh batch the step trains on 2 batches replayed from that
#   store (train.passes: auto, train.replays_per_fresh: 2): while they train,
#   the workers make the next fresh batch. With the step in channels_last on
#   the core the workers leave (this stop) it waits for the generator 64 % of
#   the time, yet 4 replays took the run from 17.9 to 25.0 min (the workers
#   lost the core the step took) for 90.80 against 90.35 % synthetic and
#   93.4 / 93.6 against 93.1 / 92.5 % on the real composites, one seed each;
#   over four seeds of benchmarks/recipe_variants.py they scored 92.45 / 91.6 %
#   (still / shaken) against 91.7 / 90.4 % with 2 (README, "The fall map"):
#   4 is the more accurate choice where the time is there. Before that, 1.5x the fresh clips with 2
#   replays instead of 4 (0.9x the steps, 1.24x the run time) scored, over
#   two seeds, 89.85 / 88.5 against 87.9 / 88.6 % on the synthetic test split,
#   92.2 / 91.1 against 91.7 / 91.6 % (still) and 92.2 / 90.7 against 91.6 /
#   90.1 % (shaken) on the real composites, with real specificity 97.5-98.6
#   against 96.1-97.9 % (README, "Results on real frames"): about a point,
#   mostly within the seeds' spread. The count is fixed, not "as many
#   as fit while the generator works", so the run takes the same steps on
#   any machine: timed replays gave models whose false alarms on empty real
#   water ranged from 1 % to 29 % (README, "Results on real frames");
# * a small batch-normalised CNN (thermalsynth_torch.models:small_cnn: seven
#   conv layers, stride-2 first, global max + mean head) instead of AlexNet or
#   ResNet-18, which at lr 1e-3..1e-2 were still at chance after 4,800 clips
#   (small_cnn_full_res, a full-resolution first layer, did worse here: its
#   steps are 0.6x as fast, so fewer replayed steps, and it reads a camera
#   shake of the real frames as a fall more often; README, "Results on real
#   frames");
# * an auxiliary loss on where the fall is (train.fall_map_weight: 1.0,
#   thermalsynth_torch.fall_map): a 1x1 convolution on the network's features at
#   1/8 of the input predicts which cells of the crop hold the falling person's
#   pixels, from the sample's own mask; training only, the saved model is the
#   detector alone. Over four seeds on the same 10,000 clips it gained 1.7 points
#   on the validation split and 1.2-1.55 on the real composites, and found 9
#   points more of the mannequins (benchmarks/recipe_variants.py; README, "The
#   fall map");
# * AdamW with a onecycle learning-rate schedule: with the previous four-layer
#   small CNN on 8,000 cached clips, six passes reached 93 % test accuracy
#   against 90 % for SGD (lr 5e-3, momentum 0.9) in the same steps;
# * float32: bfloat16 autocast (train.amp) takes 0.45x the time of the float32
#   step on a CPU with bfloat16 instructions (avx512_bf16: the AMD EPYC of
#   2026-12-24; benchmarks/train_step.py --amp) and 1.5x on one without, and
#   over four seeds on the same clips it scored 1.0-1.2 points lower on the
#   real composites, one seed calling 24 of 97 empty real stills falls
#   (benchmarks/recipe_variants.py, fall_map_pw30_cl_bf16), so it is off.
# Results (synthetic and real-background) and run time: README, "Results".
# benchmarks/detector_variants.py compares architectures on the same clips,
# scored on the validation split; benchmarks/recipe_variants.py compares recipe
# changes (photometric jitter, shifts, width, weight decay) with fewer distinct
# clips, on this config's clips, scored on the validation split and the real
# composites (README, "What the recipe can still buy").
train:
  model: thermalsynth_torch.models:small_cnn
  optimizer: adamw
  lr: 0.003
  lr_schedule: onecycle
  weight_decay: 0.0001
  fall_map_weight: 1.0     # the auxiliary fall-map loss (thermalsynth_torch.fall_map; README, "The fall map"): training only
  fall_map_pos_weight: 30  # the person's cells against the rest (10 before): +0.6 points on validation over four seeds (README, "The fall map")
  batch_size: 32
  epochs: 2
  passes: auto
  replays_per_fresh: 2     # 4: +0.3-1.1 points on the real composites, 1.4x the run time (above); timed replays gave 4.0-4.9 on the 2-core development CPU
  val_size: 512
  test_size: 2000
  test_checkpoint: last   # the end of the onecycle schedule: 512 validation clips (+-1.1 points) could not tell the
                          # two epochs apart and twice picked the half-trained epoch 0 (README, "Results on real frames")
  num_workers: 2
  device: auto
  amp: false
  channels_last: true      # 0.52-0.72x the time of this model's step on a CPU, 0.65x beside the two workers (benchmarks/train_step.py)
  torch_threads: auto      # the step gets the cores the two workers leave: 1 here (2 before: 1.4-2.0x slower beside the workers)
  out_dir: runs/quick
  log_every: 10
dataset:
  epoch_size: 15000        # fresh clips per epoch: 469 fresh steps of 32, each but the last followed by 2 replayed ones (936)
  max_resample: 200        # the contrast rule below redraws faint falls too: about 10 tries per after-entry fall
  min_visible_contrast: 16 # a fall must stand out of the water texture (README, "What a fall label means")
  after_entry_windows: 4   # other frame windows of an invisible after-entry fall first: samples of the same distribution, 0.72x the time per after-entry fall
  background_cache: 0      # backgrounds hardly repeat (background.n_clips): nothing worth keeping
  keep_fall_phase: true    # redrawn falls keep their phase: 37 % of the fall clips after entry, as drawn (false: 18.5 %; 12 % with 1 window); 1.22x per fall clip (README, "Which phases the falls show")
# The embedded default made to stand in for real footage (issues 13/14): the
# same stand-in as configs/default.yaml (its comments say what each key does).
shader:
  gain: 3.16
  level: 0.0
  display: agc
background:
  n_clips: 1000000         # each clip's background drawn from a million, not 256 (README, "Backgrounds: one per clip")
  disjoint_splits: true    # train, validation and test from their own thirds: test backgrounds never trained on
  frame_interval_s: 0.04
  look: measured
  scene_reflection: [0.25, 1.5]
people:
  preset: insulated
  contrast_range: [0.5, 2.0]
  mannequin_ratio: 0.15
  bystander_ratio: 0.2
  reflections: true
  body_pool: 128
motion:
  after_entry_weight: 0.4
sensor:
  enabled: true
distractors:
  gull_probability: 0.15
  floating_probability: 0.15
  boat_probability: 0.1
  glint_probability: 0.2
ripples:
  enabled: true
eval:
  real_backgrounds: ../shared/data/ltd
  real_samples: 1000
