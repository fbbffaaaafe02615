"""The shipped configurations, installed as the package ``thermalsynth_torch.configs``.

pyproject.toml maps this folder into the package, so ``load_config("quick")``
reads ``quick.yaml`` from here in a checkout, an editable install and a wheel
alike (see :func:`thermalsynth_torch.config.shipped_configs`).
"""
