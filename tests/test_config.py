"""Typed run configuration: defaults, YAML files, dotted overrides, errors and the presets."""
from __future__ import annotations

import dataclasses
import inspect
from pathlib import Path

import pytest
import yaml

from torchtrack.config import (ConfigError, DemoConfig, RunConfig, load_config, merge,
                               parse_setting, save_config, to_dict)
from torchtrack.likelihood import PoseCost
from torchtrack.optim import APF, HPSO, PF
from torchtrack.track import make_optimiser
from torchtrack.run import ALGOS, resolve_config, build_parser
from torchtrack.track.tracker import LikelihoodConfig, ObserveConfig, TrackerConfig

CONFIGS = Path(__file__).resolve().parents[1] / "configs"
CONFIG_CLASSES = (RunConfig, DemoConfig, TrackerConfig, LikelihoodConfig, ObserveConfig)


# ------------------------------------------------------------------ defaults
@pytest.mark.parametrize("cls", CONFIG_CLASSES, ids=lambda c: c.__name__)
def test_every_field_has_a_default(cls):
    missing = [f.name for f in dataclasses.fields(cls)
               if f.default is dataclasses.MISSING and f.default_factory is dataclasses.MISSING]
    assert missing == []
    cls()                                   # constructible from defaults alone
    assert cls.__dataclass_params__.frozen


@pytest.mark.parametrize("cls", (RunConfig, DemoConfig, TrackerConfig), ids=lambda c: c.__name__)
def test_every_field_is_documented(cls):
    doc = inspect.getdoc(cls)
    undocumented = [f.name for f in dataclasses.fields(cls) if f.name not in doc]
    assert undocumented == []


def test_likelihood_fields_are_pose_cost_options():
    """LikelihoodSettings is documented by PoseCost: every field is one of its keyword options;
    PoseCost's defaults are the settings' (the tracker's), PoseCost.framework differs from them
    only by the two-way term."""
    from torchtrack.likelihood import FRAMEWORK_LIKELIHOOD, LikelihoodSettings
    params = inspect.signature(PoseCost.__init__).parameters
    assert "settings" in params
    for f in dataclasses.fields(LikelihoodSettings):
        assert f.name in params, f"{f.name} is not a PoseCost option"
        assert params[f.name].default is None, f.name        # None: the settings' value
    assert LikelihoodConfig is LikelihoodSettings and LikelihoodSettings().bidirectional_weight == 3.0
    assert dataclasses.replace(FRAMEWORK_LIKELIHOOD, bidirectional_weight=3.0, invalid_mode="soft",
                               keypoint_weight=1.0) == LikelihoodSettings()
    assert FRAMEWORK_LIKELIHOOD.bidirectional_weight == 0.0


def test_no_config_names_a_device():
    for cls in CONFIG_CLASSES:
        assert not any("device" in f.name for f in dataclasses.fields(cls)), cls.__name__
    assert "device" not in yaml.safe_dump(to_dict(RunConfig()))


def test_defaults_round_trip_through_yaml(tmp_path):
    cfg = RunConfig()
    save_config(cfg, tmp_path / "c.yaml")
    assert load_config([tmp_path / "c.yaml"]) == cfg
    assert RunConfig().algo == "hpso" and RunConfig().tracker.init == "auto"
    assert RunConfig().demo.size == (320, 240) and RunConfig().demo.frames == 20


# ------------------------------------------------------------------ overrides
def test_yaml_override(tmp_path):
    path = tmp_path / "c.yaml"
    path.write_text("algo: apf\noptim: {particles: 600, layers: 5}\ntracker: {init: given, seed: 7}\n"
                    "demo: {size: [160, 120]}\n")
    cfg = load_config([path])
    assert cfg.algo == "apf"
    assert cfg.optim == {"particles": 600, "layers": 5}
    assert cfg.tracker.init == "given" and cfg.tracker.seed == 7
    assert cfg.tracker.spread_mm == TrackerConfig().spread_mm          # untouched fields kept
    assert cfg.demo.size == (160, 120) and isinstance(cfg.demo.size, tuple)


def test_later_files_and_settings_win(tmp_path):
    a, b = tmp_path / "a.yaml", tmp_path / "b.yaml"
    a.write_text("algo: pf\noptim: {particles: 7200}\n")
    b.write_text("optim: {beta: 10.0}\n")
    cfg = load_config([a, b], ["optim.particles=3000"])
    assert cfg.algo == "pf" and cfg.optim == {"particles": 3000, "beta": 10.0}


def test_dotted_set_overrides_nested_fields():
    cfg = load_config(settings=["optim.particles=20", "tracker.init=canonical", "demo.size=160x120",
                                "likelihood.edge_step=2.5", "tracker.seed=3", "frames=0:4"])
    assert cfg.optim == {"particles": 20} and isinstance(cfg.optim["particles"], int)
    assert cfg.tracker.init == "canonical" and cfg.tracker.seed == 3
    assert cfg.demo.size == (160, 120)
    assert cfg.likelihood.edge_step == 2.5
    assert cfg.frames == "0:4"


def test_set_values_are_coerced_to_the_field_type():
    cfg = load_config(settings=["demo.frames=2", "likelihood.min_segments=3",
                                "likelihood.reject_invalid=false", "demo.size=[64, 48]",
                                "likelihood.render_tau=1"])
    assert cfg.demo.frames == 2
    assert cfg.likelihood.reject_invalid is False
    assert cfg.demo.size == (64, 48)
    assert isinstance(cfg.likelihood.render_tau, float) and cfg.likelihood.render_tau == 1.0


def test_parse_setting():
    assert parse_setting("a.b.c=1.5") == {"a": {"b": {"c": 1.5}}}
    assert parse_setting("x=[1, 2]") == {"x": [1, 2]}
    with pytest.raises(ConfigError, match="key=value"):
        parse_setting("optim.particles")


# ------------------------------------------------------------------ errors
def test_unknown_key_lists_valid_keys():
    with pytest.raises(ConfigError) as err:
        load_config(settings=["tracker.nonsense=1"])
    msg = str(err.value)
    assert "tracker.nonsense" in msg
    for name in ("init", "seed", "spread_mm", "auto_headings"):
        assert name in msg
    with pytest.raises(ConfigError) as err:
        merge(RunConfig(), {"algorithm": "pf"})
    assert "algorithm" in str(err.value) and "algo" in str(err.value) and "optim" in str(err.value)


def test_unknown_yaml_key(tmp_path):
    path = tmp_path / "c.yaml"
    path.write_text("demo: {fps: 30}\n")
    with pytest.raises(ConfigError, match=r"demo\.fps.*motion"):
        load_config([path])


@pytest.mark.parametrize("setting, pattern", [
    ("demo.frames=many", "demo.frames.*int"),
    ("demo.frames=2.5", "demo.frames.*int"),
    ("likelihood.reject_invalid=maybe", "true/false"),
    ("demo.size=1x2x3", "2 values"),
    ("likelihood.edge_step=fast", "float"),
    ("tracker.init=sideways", "auto.*canonical.*given"),
    ("tracker=3", "mapping"),
    ("optim=7", "mapping"),
])
def test_bad_value_errors(setting, pattern):
    with pytest.raises(ConfigError, match=pattern):
        load_config(settings=[setting])


def test_missing_config_file(tmp_path):
    with pytest.raises(ConfigError, match="not found"):
        load_config([tmp_path / "absent.yaml"])


def test_unknown_algo_lists_valid_ones(tmp_path):
    parser = build_parser()
    with pytest.raises(ConfigError) as err:
        resolve_config(parser.parse_args(["--algo", "ga"]))
    assert all(a in str(err.value) for a in ALGOS)
    path = tmp_path / "c.yaml"
    path.write_text("algo: cmaes\n")
    with pytest.raises(ConfigError) as err:
        resolve_config(parser.parse_args(["--config", str(path)]))
    assert "cmaes" in str(err.value) and all(a in str(err.value) for a in ALGOS)


def test_cli_flags_override_config(tmp_path):
    args = build_parser().parse_args(["--config", str(CONFIGS / "pf_setup_b.yaml"), "--algo", "PF",
                                      "--init", "given", "--seed", "5", "--frames", "1:3",
                                      "--set", "optim.particles=50"])
    cfg = resolve_config(args)
    assert cfg.algo == "pf" and cfg.optim == {"particles": 50}
    assert cfg.tracker.init == "given" and cfg.tracker.seed == 5 and cfg.frames == "1:3"


# ------------------------------------------------------------------ presets
PRESETS = {            # file: (optimiser class, evaluations per frame, extra checks)
    "hpso.yaml": (HPSO, 7200, {"particles": 10, "iterations": 60, "mode": "sequential", "passes": 1}),
    "hpso_two_pass.yaml": (HPSO, 7200, {"particles": 10, "iterations": 30, "mode": "sequential", "passes": 2}),
    "hpso_parallel.yaml": (HPSO, 7200, {"particles": 10, "iterations": 60, "mode": "parallel"}),
    "pf_setup_a.yaml": (PF, 7200, {"particles": 7200}),
    "pf_setup_b.yaml": (PF, 3000, {"particles": 3000}),
    "apf_setup_a.yaml": (APF, 7200, {"particles": 1440, "layers": 5}),
    "apf_setup_b.yaml": (APF, 3000, {"particles": 600, "layers": 5}),
    "demo.yaml": (HPSO, 7200, {"particles": 10, "passes": 3}),
}


def test_presets_are_all_listed():
    assert sorted(p.name for p in CONFIGS.glob("*.yaml")) == sorted(PRESETS)


@pytest.mark.parametrize("name", sorted(PRESETS))
def test_preset_builds_its_optimiser(name):
    cls, budget, checks = PRESETS[name]
    path = CONFIGS / name
    assert "device" not in path.read_text()
    cfg = load_config([path])
    opt = make_optimiser(cfg.algo, **cfg.optim)
    assert type(opt) is cls
    assert opt.budget == budget
    for key, value in checks.items():
        assert getattr(opt, key) == value, key
    if cls is HPSO:
        assert len(opt.groups) == 12


def test_demo_preset_matches_the_demo_defaults():
    cfg = load_config([CONFIGS / "demo.yaml"])
    assert cfg.demo == DemoConfig()
    assert cfg.tracker == TrackerConfig()
    assert cfg.data is None
