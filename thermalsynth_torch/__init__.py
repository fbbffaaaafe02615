"""thermalsynth_torch: synthetic thermal surveillance clips, rendered on the fly.

Reproduces the ThermalSynth pipeline (thermal shader, post-processing, screen
compositing onto real or procedural harbour backgrounds, water warp) as small
stages over tensors. See the README for what works and how fast it is.
"""
from .config import Config, ConfigError, config_from_dict, load_config, shipped_configs
from .dataset import ThermalSynthDataset

__all__ = ["Config", "ConfigError", "ThermalSynthDataset", "config_from_dict", "load_config", "shipped_configs"]
__version__ = "0.1.0"
