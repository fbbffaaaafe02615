# Default scene: the LTD harbour view (paper Table 1 camera), the embedded
# procedural backgrounds, and the paper's shader and post-processing settings.
# Every other config overrides this one; any key left out takes the value below.
seed: 0
camera:
  width: 384            # pixels
  height: 288           # pixels
  hfov_deg: 21.7        # degrees
shader:
  temperature_k: 300.5  # kelvin (paper 3.3)
  material: human_skin  # Table 1: human_skin, cotton, asphalt, water, snow; paper_uniform = 0.972
  material_emissivity: null   # set a number in [0, 1] to override `material`
  blend_factor: 0.31
  blend_factor_on: color      # eps = 0.31 * eps_colour + 0.69 * eps_material
  gain: 0.05            # G of Eq. 4
  level: 20.0           # L of Eq. 4, 8-bit levels
postprocess:
  blur_kernel: 3        # 3x3 Gaussian (paper 3.4)
  blur_sigma: 0.8493218 # kernel = [1, 2, 1] / 4 exactly
  noise_amount: 0.1     # lerp weight of uniform noise on the person
  noise_low: 0.0
  noise_high: 255.0
  jpeg_quality: 5
  jpeg_backend: opencv  # opencv (libjpeg, exact) or kornia (differentiable)
  roi_margin: 8
  use_roi: true
background:
  source: procedural    # procedural | folder | ltd
  path: null
  n_clips: 256
  seed: 0
warp:
  # Water polygon, image pixels, top-left, top-right, bottom-right, bottom-left.
  # Derived by tools/derive_water_polygon.py from the real LTD frames.
  polygon: [[0.0, 106.0], [55.2, 106.0], [127.5, 287.0], [0.0, 287.0]]
  height: 185
  width: 115
  backend: kornia
clip:
  n_frames: 3
demo:
  n_samples: 8
  out: demo_out
