"""Configuration: defaults, overrides, and errors that name the key."""
import pytest

from ncdtruss import InputError, load_config


def test_defaults_are_the_papers():
    c = load_config()
    assert (c.specimen.nx, c.specimen.ny, c.specimen.disorder, c.specimen.connectivity) == (10, 10, 0.5, 1.1)
    assert c.material.detach_strain == 0.005 and c.material.c0 == 1.0
    assert c.load.control == "stress" and c.load.resolved_targets() == [0.0, -0.015, 0.0]
    assert c.load.increments == 100 and c.scheme.name == "event"


def test_file_and_overrides(tmp_path):
    p = tmp_path / "c.toml"
    p.write_text('[specimen]\ndisorder = 0.3\nnx = 8\n[load]\ntargets = [0.0, -0.01]\n')
    c = load_config(str(p), ["scheme.name=staggered", "load.increments=7"])
    assert c.specimen.disorder == 0.3 and c.specimen.nx == 8
    assert c.load.targets == [0.0, -0.01] and c.load.increments == 7 and c.scheme.name == "staggered"


def test_round_trip_through_toml(tmp_path):
    c = load_config(None, ["specimen.disorder=0.25", "load.control=strain"])
    p = tmp_path / "c.toml"
    p.write_text(c.to_toml())
    assert load_config(str(p)).to_dict() == c.to_dict()


@pytest.mark.parametrize("override,needle", [
    ("specimen.disorder=1.5", "specimen.disorder"),
    ("specimen.disorder=-0.1", "specimen.disorder"),
    ("specimen.connectivity=0", "specimen.connectivity"),
    ("material.detach_strain=0", "material.detach_strain"),
    ("material.c0=-1", "material.c0"),
    ("specimen.nx=3", "specimen.nx"),
    ("specimen.ny=1", "specimen.ny"),
    ("scheme.name=fancy", "scheme.name"),
    ("scheme.reattach=never", "scheme.reattach"),
    ("load.control=torque", "load.control"),
    ("load.targets=[]", "load.targets"),
    ("load.targets=[0.0, 0.0]", "load.targets"),
    ("load.targets=[0.01, -0.01]", "load.targets"),
    ("load.increments=0", "load.increments"),
    ("load.increments=2.5", "load.increments"),
    ("specimen.nx=ten", "specimen.nx"),
])
def test_bad_values_name_the_key(override, needle):
    with pytest.raises(InputError, match=needle.replace(".", r"\.")):
        load_config(None, [override])


def test_unknown_key_suggests_the_nearest():
    with pytest.raises(InputError, match="specimen.disorde.*did you mean 'disorder'"):
        load_config(None, ["specimen.disorde=0.3"])
    with pytest.raises(InputError, match=r"unknown section \[specimn\].*'specimen'"):
        load_config(None, ["specimn.nx=4"])


def test_bad_file(tmp_path):
    with pytest.raises(InputError, match="no such file"):
        load_config(str(tmp_path / "missing.toml"))
    p = tmp_path / "bad.toml"
    p.write_text("[specimen\nnx = 3")
    with pytest.raises(InputError, match="not valid TOML"):
        load_config(str(p))
    p.write_text("[material]\nS = 0.01\n")
    with pytest.raises(InputError, match=r"bad\.toml: unknown key material\.S"):
        load_config(str(p))
