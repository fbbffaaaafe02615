# Default configuration: the LTD harbour scene (paper Table 1 camera, calibrated
# against measured ground points), the embedded procedural backgrounds, the
# paper's shader (Eq. 1-4) and post-processing (3x3 blur, uniform noise, JPEG
# quality 5), made to stand in for real 25 FPS footage: the shader gain
# calibrated against real pedestrians with a per-clip contrast spread, water
# advanced by the real frame interval, and the sensor model (camera shake,
# gain breathing, tone, noise, blur, compression). The paper presets
# (configs/paper_*.yaml) keep the paper's uniform appearance, G = 0.05, 1 FPS
# and no sensor model: they take the built-in defaults. A key left out takes
# its built-in default. Each key is documented (units, allowed range) in
# thermalsynth_torch/config.py.
seed: 0
camera:
  width: 384
  height: 288
  hfov_deg: 21.7
shader:
  temperature_k: 300.5
  material: human_skin
  material_emissivity: null
  blend_factor: 0.31
  blend_factor_on: color
  gain: 3.16                # agc: calibrated against real LTD pedestrians (docs/calibration.md); the paper's G is 0.05
  level: 0.0
  display: agc              # the camera's automatic gain: contrast over the scene's air temperature (display.py)
postprocess:
  blur_kernel: 3
  blur_sigma: 0.8493218
  noise_amount: 0.1
  noise_low: 0.0
  noise_high: 255.0
  jpeg_quality: 5
  jpeg_backend: opencv
  roi_margin: 8
  use_roi: true
background:
  source: procedural
  path: null
  n_clips: 1000000          # each clip's background drawn from a million, not 256: with 256 reused ones the detector learnt them (README, "Backgrounds: one per clip")
  frame_interval_s: 0.04    # consecutive 25 FPS frames, as the real test sets (the paper's medians: 1 s)
  seed: 0
  look: measured            # procedural water covering the measured real range (docs/backgrounds.md)
  scene_reflection: [0.25, 1.5]  # the far scene mirrored on the water, x Fresnel (docs/backgrounds.md, "The mirrored far scene")
  reuse: 1                  # a background draw per sample; 4 makes clips 0.74-0.84x the time, real-frame scores within the seeds' spread (README, "Backgrounds", "Sharing a background")
  disjoint_splits: true     # train, val and test draw from their own thirds of n_clips: no test background is ever trained on (with a shared draw 46 of the quick run's 2,000 test clips had a training clip's background)
  mix: []
warp:
  polygon: [[0.0, 106.0], [55.2, 106.0], [127.5, 287.0], [0.0, 287.0]]
  height: 185
  width: 115
  backend: opencv
sensor:                     # what the real camera adds (thermalsynth_torch/sensor.py); off in the paper presets
  enabled: true
  still_ratio: 0.25
  pointing_px: 1.5
  drift_px: 0.3
  jitter_px: 0.6
  gain_jitter: 0.02
  offset_jitter: 2.0
  brightness: [-12.0, 12.0]
  contrast: [0.8, 1.25]
  gamma: [0.8, 1.25]
  noise_sigma: [0.5, 4.0]
  fpn_sigma: [0.0, 1.5]
  blur_sigma: [0.0, 0.7]
  jpeg_ratio: 0.5
  jpeg_quality: [40.0, 95.0]
clip:
  n_frames: 3
scene:
  image_points: [[100.0, 216.0], [68.0, 144.0], [258.0, 132.0], [320.0, 154.0]]
  ground_points: [[0.0, 15.0], [0.0, 54.6], [12.8, 50.1], [12.4, 33.1]]
  solve_focal: true
  drop_m: 2.5
  wall_batter_m: 0.5
  render_roi: true
  quay_y_range: [12.0, 58.0]
  occluder_polygons: [[[172.0, 0.0], [189.0, 0.0], [198.0, 288.0], [178.0, 288.0]], [[0.0, 274.0], [140.0, 268.0],
      [140.0, 281.0], [0.0, 287.0]]]
people:
  preset: insulated         # surface temperatures from the air, clothing insulation, wet cooling (display.py)
  skin_temperature_k: 306.0
  clothing_temperature_k: [298.0, 303.0]
  clothing_emissivity: [0.75, 0.95]
  skin_emissivity: 0.95
  lod: auto
  contrast_range: [0.5, 2.0]   # per-clip gain multiplier: people from faint to saturated
  clothing_clo_cold: [1.5, 3.0]
  clothing_clo_warm: [0.3, 1.0]
  mannequin_ratio: 0.15     # cold mannequins among the falls (the paper's Dummy set)
  mannequin_offset_k: [-3.0, 3.0]
  mannequin_emissivity: [0.85, 0.95]
  mannequin_articulation: [0.0, 0.4]
  wet_time_constant_s: [1.0, 4.0]
  wet_residual: [0.2, 0.5]
  bystander_ratio: 0.2      # other people on the quay (hard negatives; falls among them stay falls)
  max_bystanders: 3
  reflections: true
  water_reflectance: [0.05, 0.25]
  body_pool: 128            # phenotypes shared per generation of clips: a rest body is built once per
  body_pool_refresh: 2000   # generation, not per person (benchmarks/body_pool.py: ~0.8x the time per clip)
motion:
  frame_interval_s: 0.04
  fall_ratio: 0.5
  empty_ratio: 0.2
  fall_kinds: [trip_topple, slip_backwards, jump_feet_first, dive_head_first, stumble_sideways]
  no_fall_kinds: [walk, run, stand, sit_edge, lean_over, walk_near_edge]
  walk_speed_range_m_s: [1.0, 1.8]
  run_speed_range_m_s: [2.5, 5.0]
  walk_cadence_range_steps_s: [1.8, 2.0]
  run_cadence_range_steps_s: [2.8, 3.2]
  jump_speed_range_m_s: [2.0, 4.0]
  jump_elevation_range_deg: [15.0, 55.0]
  dive_elevation_range_deg: [5.0, 35.0]
  jump_entry_pitch_range_deg: [-15.0, 20.0]
  dive_entry_pitch_range_deg: [100.0, 170.0]
  float_depth_range: [0.25, 0.35]
  after_entry_weight: 0.4   # falls seen seconds after entry, as real annotations label them
  fall_window: phase        # full: whole falls as long clips, for benchmarks/fall_alarms.py
  after_entry_s: [1.4, 5.7]
dataset:
  min_visible_px: 12
  max_resample: 200         # after-entry falls are often too small, submerged or faint to see: more redraws (about 12 per after-entry fall)
  min_visible_contrast: 16  # 12 px of the person 16 levels off the background: out of the water texture (README, "What a fall label means")
  after_entry_windows: 4    # other frame windows of an invisible after-entry fall before a new fall (0.72x its time; 1: off)
  keep_fall_phase: true     # a redrawn fall keeps its phase: 37 % of the fall clips after entry, as drawn (false: 18.5 %); 1.22x per fall clip (README, "Which phases the falls show")
  generation_batch: 16      # samples a worker makes together, their bodies skinned in one call per round (the same samples for any value)
  background_cache: 0       # backgrounds hardly repeat (background.n_clips): nothing worth keeping
  epoch_size: 138000
  train_overrides: []       # section.key=value the training clips alone are made with (e.g. more hard negatives); none here
train:
  model: alexnet
  num_classes: 2
  weights: null
  optimizer: sgd
  lr_schedule: constant
  warmup_fraction: 0.15
  passes: 1                 # or auto: replay from memory while the generator works (trainer.py)
  max_passes: 8
  replays_per_fresh: null   # with passes: auto, an integer: exactly that many replayed steps per fresh batch (the same run on any machine)
  augment_gain: [1.0, 1.0]  # photometric jitter of each training step's clips (thermalsynth_torch.augment): gain,
  augment_gamma: [1.0, 1.0] # gamma (both log-uniform) and offset in 8-bit levels, per clip and use; all identity: off
  augment_offset: [0.0, 0.0]
  fall_map_weight: 0.0      # > 0: an auxiliary loss on where the fall's pixels are (thermalsynth_torch.fall_map; configs/quick.yaml: 1.0)
  fall_map_layer: auto      # the module it reads (auto: the last at 1/8 of the input or finer)
  fall_map_pos_weight: 10.0
  fall_map_classes: [fall]  # the maps the head predicts: also person, gull, floating, boat, glint (the scene map's other channels)
  lr: 0.001
  momentum: 0.9
  weight_decay: 0.0
  batch_size: 32
  epochs: 20
  val_size: 34596
  test_size: 2000
  test_checkpoint: best     # or last (last.pt): what the test and the real-background scoring take
  num_workers: 2
  device: auto
  amp: false
  channels_last: false      # true: 0.52-0.72x the small CNN's CPU step, 0.77-0.87x ResNet-18's (benchmarks/train_step.py)
  torch_threads: auto       # the training process's threads: on a CPU the cores less num_workers, at least 1
  out_dir: runs/default
  log_every: 20
eval:
  threshold: 0.5
  target_sensitivity: null
  stride: 1
  batch_size: 64
  real_backgrounds: null
  real_samples: 1000
demo:
  n_samples: 8
  out: demo_out
distractors:                # hard negatives in the water crop (thermalsynth_torch/distractors.py); off in the paper presets
  gull_probability: 0.15
  floating_probability: 0.15
  boat_probability: 0.1
  glint_probability: 0.2
  max_per_clip: 2
  gull_span_m: [0.9, 1.5]
  gull_speed_m_s: [5.0, 15.0]
  gull_altitude_m: [0.5, 6.0]
  gull_land_ratio: 0.25
  gull_sit_ratio: 0.25
  gull_contrast: [30.0, 120.0]
  floating_size_m: [0.2, 1.0]
  floating_drift_m_s: [0.0, 0.5]
  floating_contrast: [-15.0, 25.0]
  floating_ambient_ratio: 0.0   # share of floating objects at a temperature between the air's and the water's (the display's level, like a cold mannequin afloat)
  floating_ambient_mix: [0.0, 1.0]
  floating_ambient_gain: [0.5, 2.0]
  boat_length_m: [3.0, 6.0]
  boat_speed_m_s: [1.0, 4.0]
  boat_hot_contrast: [40.0, 150.0]
  boat_hull_contrast: [-10.0, 15.0]
  boat_wake_contrast: [-20.0, 30.0]
  glint_size_px: [1.0, 3.0]
  glint_count: [5.0, 40.0]
  glint_cluster_radius_m: [0.5, 4.0]
  glint_on_probability: 0.5
  glint_contrast: [40.0, 150.0]
ripples:                    # the water's answer to a fall: splash and rings (thermalsynth_torch/ripples.py); off in the paper presets
  enabled: true
  wavelength_m: [0.2, 0.8]
  ring_amplitude_levels: [3.0, 15.0]
  splash_amplitude_levels: [15.0, 40.0]
  splash_diameter_m: [1.0, 3.0]
  splash_duration_s: [0.3, 1.0]
  bob_period_s: [1.0, 2.5]
  bob_amplitude_levels: [0.5, 3.0]
weather:                    # mist and rain over the whole clip (thermalsynth_torch/weather.py): off here too (README, "Mist and rain": trained with them, no gain measured)
  mist_probability: 0.0     # share of clips seen through mist: Koschmieder over each pixel's distance, the gain restretching
  mist_visibility_m: [400.0, 4000.0]
  mist_lwir_ratio: [0.3, 1.0]
  mist_restretch: [0.0, 1.0]
  rain_probability: 0.0     # share of clips with the drops' speckle on the water
  rain_rate_mm_h: [0.5, 10.0]
  rain_levels: [1.0, 4.0]
