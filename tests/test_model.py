import numpy as np
import pytest
import yaml

from planecal.core.model import Model, ModelError
from planecal.data.io import dump_model, load_model, model_from_dict
from planecal.errors import InputError

TABLE4 = {
    "gamma1", "gamma2", "gamma3", "gamma4", "gamma5", "gamma6",
    "alpha0", "alpha1", "alpha2", "alpha3", "alpha4", "alpha5", "beta2",
    "a1", "a3", "a4", "a5", "a6", "d0", "d3", "d4", "d5", "d6",
}


def test_puma_has_the_23_free_parameters_of_table4():
    puma = load_model("puma560")
    assert set(puma.free_names(fixed=("a2",))) == TABLE4
    assert len(puma.free_names(fixed=("a2",))) == 23
    assert len(puma.free_names()) == 24


def test_status():
    puma = load_model("puma560")
    assert puma.status("gamma0") == "defined"
    assert puma.status("d1") == "defined"
    assert puma.status("d2") == "defined"  # hayati row
    assert puma.status("beta3") == "defined"  # dh row
    assert puma.status("alpha6") == "defined"
    assert puma.status("a2", fixed=("a2",)) == "fixed"
    assert puma.status("beta2") == "free"


def test_yaml_round_trip():
    puma = load_model("puma560")
    again = model_from_dict(yaml.safe_load(dump_model(puma)), "x")
    np.testing.assert_allclose(again.params, puma.params, atol=1e-12)
    assert again.conventions == puma.conventions
    np.testing.assert_allclose(again.joint_limits, puma.joint_limits)


def test_bad_names_are_named():
    puma = load_model("puma560")
    with pytest.raises(ModelError, match="'foo' is not a parameter name"):
        puma.free_names(fixed=("foo",))
    with pytest.raises(ModelError, match="names row 9"):
        puma.index("a9")


def test_model_is_immutable():
    puma = load_model("puma560")
    with pytest.raises(ValueError):
        puma.params[0, 0] = 1.0


def test_unknown_yaml_key():
    with pytest.raises(InputError, match=r"links\[1\]: unknown key"):
        model_from_dict({"name": "x", "links": [{"d": 1}, {"dd": 2}]}, "m.yaml")


def test_model_direct_construction_checks_shape():
    with pytest.raises(ModelError):
        Model(name="x", params=np.zeros((1, 5)), conventions=("dh",))
