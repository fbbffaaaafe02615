import pytest

from thermalsynth_torch import ConfigError, load_config, shipped_configs
from thermalsynth_torch.config import config_from_dict, parse_override

from conftest import REPO

# What configs/default.yaml changes on top of the built-in (paper) defaults: the
# real-footage stand-in of the README ("The default against the paper").
DEFAULT_YAML_CHANGES = {
    ("shader", "gain"): 3.16,
    ("shader", "level"): 0.0,
    ("shader", "display"): "agc",
    ("background", "frame_interval_s"): 0.04,
    ("background", "look"): "measured",
    ("background", "scene_reflection"): (0.25, 1.5),
    ("background", "n_clips"): 1000000,
    ("background", "disjoint_splits"): True,
    ("people", "preset"): "insulated",
    ("people", "contrast_range"): (0.5, 2.0),
    ("people", "mannequin_ratio"): 0.15,
    ("people", "bystander_ratio"): 0.2,
    ("people", "reflections"): True,
    ("people", "body_pool"): 128,
    ("motion", "after_entry_weight"): 0.4,
    ("sensor", "enabled"): True,
    ("distractors", "gull_probability"): 0.15,
    ("distractors", "floating_probability"): 0.15,
    ("distractors", "boat_probability"): 0.1,
    ("distractors", "glint_probability"): 0.2,
    ("ripples", "enabled"): True,
    ("dataset", "max_resample"): 200,
    ("dataset", "min_visible_contrast"): 16.0,
    ("dataset", "after_entry_windows"): 4,
    ("dataset", "keep_fall_phase"): True,
    ("dataset", "background_cache"): 0,
}


def test_default_yaml_is_the_builtins_plus_the_stand_in():
    import yaml

    text = (REPO / "configs" / "default.yaml").read_text()
    default, builtin = load_config(REPO / "configs" / "default.yaml").to_dict(), load_config().to_dict()
    raw = yaml.safe_load(text)
    differing = set()
    for section, values in builtin.items():
        if not isinstance(values, dict):
            assert default[section] == values, section
            continue
        assert set(raw[section]) == set(values), f"default.yaml lists every key of {section}"
        differing |= {(section, k) for k in values if default[section][k] != values[k]}
    assert differing == set(DEFAULT_YAML_CHANGES)
    for (section, key), value in DEFAULT_YAML_CHANGES.items():
        got = default[section][key]
        assert (tuple(got) if isinstance(got, list) else got) == value


def test_override_sets_nested_value_and_parses_yaml_types():
    cfg = load_config(None, ["postprocess.jpeg_quality=20", "shader.material_emissivity=0.9",
                             "postprocess.use_roi=false"])
    assert cfg.postprocess.jpeg_quality == 20
    assert cfg.shader.material_emissivity == 0.9
    assert cfg.postprocess.use_roi is False
    assert parse_override("a.b.c=[1, 2]") == {"a": {"b": {"c": [1, 2]}}}


def test_exponents_without_a_dot_are_numbers_in_overrides_and_files(tmp_path):
    # YAML 1.1 (PyYAML) reads 1e-3 as a string; the config loader reads it as the number a user means
    cfg = load_config(None, ["train.lr=1e-3", "shader.gain=5E-1"])
    assert cfg.train.lr == 0.001 and cfg.shader.gain == 0.5
    (tmp_path / "c.yaml").write_text("train:\n  lr: 2e-4\n  weight_decay: -1.5e+0\n")
    with pytest.raises(ConfigError, match="train.weight_decay"):  # read as -1.5, then out of range
        load_config(tmp_path / "c.yaml")
    (tmp_path / "c.yaml").write_text("train:\n  lr: 2e-4\n")
    assert load_config(tmp_path / "c.yaml").train.lr == 0.0002
    assert parse_override("a.b=1e5") == {"a": {"b": 100000.0}} and parse_override("a.b=e5") == {"a": {"b": "e5"}}
    with pytest.raises(ConfigError, match="dataset.epoch_size: expected an integer, got 1000.0"):
        load_config(None, ["dataset.epoch_size=1e3"])


def test_int_is_accepted_for_float_but_not_bool():
    assert load_config(None, ["shader.temperature_k=300"]).shader.temperature_k == 300.0
    with pytest.raises(ConfigError, match="shader.temperature_k"):
        load_config(None, ["shader.temperature_k=true"])


@pytest.mark.parametrize(
    "override, key, fragment",
    [
        ("postprocess.jpeg_quality=0", "postprocess.jpeg_quality", "allowed: >= 1 and <= 100"),
        ("postprocess.jpeg_quality=101", "postprocess.jpeg_quality", "<= 100"),
        ("postprocess.jpeg_quality=5.5", "postprocess.jpeg_quality", "integer"),
        ("shader.temperature_k=0", "shader.temperature_k", "> 0.0"),
        ("shader.temperature_k=-3", "shader.temperature_k", "> 0.0"),
        ("shader.material_emissivity=1.2", "shader.material_emissivity", "<= 1.0"),
        ("shader.material_emissivity=-0.1", "shader.material_emissivity", ">= 0.0"),
        ("postprocess.blur_sigma=-1", "postprocess.blur_sigma", ">= 0.0"),
        ("postprocess.blur_kernel=4", "postprocess.blur_kernel", "odd"),
        ("postprocess.jpeg_backend=pillow", "postprocess.jpeg_backend", "'opencv', 'kornia'"),
        ("postprocess.noise_amount=2", "postprocess.noise_amount", "<= 1.0"),
        ("shader.temperature_k=.nan", "shader.temperature_k", "finite"),
        ("shader.gain=abc", "shader.gain", "expected a number"),
        ("shader.blend_factor_on=both", "shader.blend_factor_on", "'color', 'material'"),
    ],
)
def test_bad_values_name_key_value_and_what_is_allowed(override, key, fragment):
    with pytest.raises(ConfigError) as e:
        load_config(None, [override])
    msg = str(e.value)
    assert msg.startswith(key) and fragment in msg
    value = override.split("=", 1)[1]
    if value not in (".nan",):
        assert value.lstrip(".") in msg or repr(value) in msg


def test_unknown_keys_are_rejected_with_the_allowed_ones():
    allowed = r"shader\.temprature_k: unknown key in shader; allowed keys: .*temperature_k"
    with pytest.raises(ConfigError, match=allowed):
        load_config(None, ["shader.temprature_k=300"])
    with pytest.raises(ConfigError, match="renderer: unknown key in top level"):
        config_from_dict({"renderer": {}})


def test_semantic_checks():
    with pytest.raises(ConfigError, match="shader.material: 'wood'"):
        load_config(None, ["shader.material=wood"])
    # An explicit emissivity makes the material name irrelevant.
    assert load_config(None, ["shader.material=wood", "shader.material_emissivity=0.8"]).shader.material == "wood"
    with pytest.raises(ConfigError, match="postprocess.noise_low"):
        load_config(None, ["postprocess.noise_low=200", "postprocess.noise_high=100"])
    with pytest.raises(ConfigError, match="background.path: required"):
        load_config(None, ["background.source=folder"])
    with pytest.raises(ConfigError, match="warp.polygon: .*collinear"):
        load_config(None, ["warp.polygon=[[0,0],[10,10],[20,20],[0,30]]"])
    with pytest.raises(ConfigError, match=r"warp.polygon\[2\]: expected \[x, y\]"):
        load_config(None, ["warp.polygon=[[0,0],[10,0],[10],[0,10]]"])
    with pytest.raises(ConfigError, match="warp.polygon: expected a list of 4 points"):
        load_config(None, ["warp.polygon=[[0,0],[10,0],[10,10]]"])


def test_file_errors(tmp_path):
    with pytest.raises(ConfigError, match="does not exist"):
        load_config(tmp_path / "nope.yaml")
    bad = tmp_path / "bad.yaml"
    bad.write_text("shader: [1, 2\n")
    with pytest.raises(ConfigError, match="not valid YAML"):
        load_config(bad)
    indented = tmp_path / "indented.yaml"
    indented.write_text("train:\n  epochs: 2\n  lr: 0.1: x\n")
    with pytest.raises(ConfigError) as err:  # one line, with the place of the mistake: the second colon, 1-based
        load_config(indented)
    assert "\n" not in str(err.value) and "line 3, column 10" in str(err.value), str(err.value)
    with pytest.raises(ConfigError, match="overrides: expected a list of 'section.key=value' strings"):
        load_config(None, "train.batch_size=4")
    lst = tmp_path / "list.yaml"
    lst.write_text("- 1\n- 2\n")
    with pytest.raises(ConfigError, match="top level must be a mapping"):
        load_config(lst)
    with pytest.raises(ConfigError, match="expected section.key=value"):
        load_config(None, ["shader.gain"])


def test_partial_file_keeps_other_defaults(tmp_path):
    p = tmp_path / "c.yaml"
    p.write_text("postprocess:\n  jpeg_quality: 50\n")
    cfg = load_config(p, ["seed=7"])
    assert cfg.postprocess.jpeg_quality == 50 and cfg.seed == 7
    assert cfg.postprocess.blur_kernel == 3 and cfg.shader.gain == 0.05
    assert cfg.to_dict()["warp"]["polygon"][1] == [55.2, 106.0]


def test_shipped_configs_load_by_name_and_equal_the_checkout_files():
    stems = sorted(p.stem for p in (REPO / "configs").glob("*.yaml"))
    assert list(shipped_configs()) == stems and {"default", "quick", "paper_alexnet"} <= set(stems)
    for name in stems:
        assert load_config(name) == load_config(REPO / "configs" / f"{name}.yaml"), name
    assert load_config("quick") != load_config()  # a name really reads its file ...
    assert load_config("quick", ["seed=3"]).seed == 3  # ... and overrides still apply on top


def test_config_names_and_paths_are_told_apart(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    with pytest.raises(ConfigError) as e:
        load_config("quik")
    msg = str(e.value)
    assert "\n" not in msg and msg.startswith("config 'quik' is not a shipped config")
    assert msg.endswith("shipped configs: " + ", ".join(shipped_configs()))
    # A path (separator or .yaml suffix) is never looked up by name.
    for path in ("quick.yaml", "configs/quick.yaml"):
        with pytest.raises(ConfigError, match=f"config file '{path}' does not exist; shipped configs: default"):
            load_config(path)
    # An existing file wins over the shipped config of the same name.
    (tmp_path / "quick").write_text("seed: 11\n")
    assert load_config("quick").seed == 11 and load_config("quick").train == load_config().train


def test_an_override_into_a_section_the_file_broke_names_the_file_s_error(tmp_path):
    # `train: 5` in the file with a train.* override: the override must not replace the bad section silently
    bad = tmp_path / "bad.yaml"
    bad.write_text("train: 5\n")
    with pytest.raises(ConfigError, match=r"^train: expected a mapping, got 5"):
        load_config(bad, ["train.out_dir=x"])
    with pytest.raises(ConfigError, match="train: expected a mapping"):
        load_config(bad)


def test_a_folder_as_config_says_it_is_a_folder(tmp_path):
    with pytest.raises(ConfigError, match="is a folder, not a YAML file"):
        load_config(tmp_path)
