"""Configurations from Python: the CLI's resolved text, and errors that name the field."""
import os

import pytest

import srtc


def test_resolved_configuration_equals_the_cli(cli, tiny):
    yaml_text = cli.run("config", "tiny.yaml").stdout
    assert tiny.to_yaml() == yaml_text
    assert tiny.to_json() == cli.run("--json", "config", "tiny.yaml").stdout
    assert tiny.name == "tiny"
    assert tiny.hash() == srtc.parse_config(yaml_text).hash()


def test_dict_round_trip_keeps_the_hash(tiny):
    d = tiny.to_dict()
    assert d["wfs"]["n_subapertures"] == 16
    assert srtc.config_from_dict(d).hash() == tiny.hash()
    d["reconstruction"]["alpha"] = 0.2
    changed = srtc.config_from_dict(d)
    assert changed.hash() != tiny.hash() and changed.calibration_hash() != tiny.calibration_hash()


def test_an_invalid_value_raises_config_error_naming_the_field(cli):
    text = "wfs:\n  n_subapertures: -3\n"
    with pytest.raises(srtc.ConfigError) as e:
        srtc.parse_config(text)
    assert "wfs.n_subapertures" in str(e.value)
    assert isinstance(e.value, srtc.Error) and isinstance(e.value, RuntimeError)
    # The same message as the CLI's.
    with open(cli.path("bad.yaml"), "w") as f:
        f.write(text)
    r = cli.run("config", cli.path("bad.yaml"), check=False)
    assert r.returncode == 3
    loaded = None
    with pytest.raises(srtc.ConfigError) as e2:
        loaded = srtc.load_config(cli.path("bad.yaml"))
    assert loaded is None
    assert str(e2.value) in r.stderr


def test_a_typo_gets_the_nearest_key():
    with pytest.raises(srtc.ConfigError) as e:
        srtc.parse_config("wfs:\n  n_subaperture: 16\n")
    assert "n_subaperture" in str(e.value) and "did you mean" in str(e.value)


def test_a_missing_file_is_an_io_error(cli):
    with pytest.raises(srtc.Error) as e:
        srtc.load_config(cli.path("no_such.yaml"))
    assert "no_such.yaml" in str(e.value)
    assert type(e.value) in (srtc.IoError, srtc.ConfigError)


def test_error_hierarchy_mirrors_the_library():
    for cls in (srtc.InvalidArgument, srtc.DimensionMismatch, srtc.NumericalError, srtc.IoError, srtc.ConfigError):
        assert issubclass(cls, srtc.Error)
    assert issubclass(srtc.Error, RuntimeError)


def test_template_loads_as_the_default_configuration():
    assert srtc.parse_config(srtc.config_template()).hash() == srtc.parse_config("{}").hash()
    assert "n_subapertures" in srtc.config_reference()


def test_example_configuration_loads_with_its_folder():
    root = os.path.join(os.path.dirname(__file__), "..", "..", "examples", "metis-lite.yaml")
    c = srtc.load_config(root)
    assert c.base_dir.endswith("examples")
