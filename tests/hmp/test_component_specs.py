"""Component specs: presets, random draws and the errors bad specs get."""

import pytest

from sb3_hmp.hmp.component_specs import PRESETS, resolve_components


def test_presets_match_the_paper():
    types = {name: [spec["type"] for spec in resolve_components(name)] for name in ("MPO", "RHPO", "NC2", "NC9", "NKCD")}
    assert types["MPO"] == ["gaussian"]
    assert types["RHPO"] == ["gaussian"] * 4
    assert types["NC2"] == ["gaussian", "categorical"]
    assert types["NKCD"] == ["gaussian", "kumaraswamy", "categorical", "discrete_gaussian"]
    nc2, nc9, nkcd = resolve_components("NC2"), resolve_components("NC9"), resolve_components("NKCD")
    assert nc2[0]["init_std"] == 0.3 and nc2[1]["n_bins"] == 2 and nc9[1]["n_bins"] == 9
    assert nkcd[0]["init_std"] == 1.0 and nkcd[1]["init_concentration"] == 1.0
    assert nkcd[2]["n_bins"] == 5 and nkcd[3]["n_bins"] == 5
    assert all(spec["net_arch"] == [200] and spec["activation"] == "elu" for spec in nkcd)


def test_specs_fill_defaults_and_keep_overrides():
    user_spec = {"type": "N", "init_std": 3.0, "net_arch": [20], "activation": "Tanh", "learning_rate": 2e-5}
    (spec,) = resolve_components([user_spec])
    assert spec == {
        "type": "gaussian",
        "init_std": 3.0,
        "net_arch": [20],
        "activation": "tanh",
        "learning_rate": 2e-5,
        "kl_bounds": {"mean": 2.5e-3, "std": 1e-6},
        "distractor": False,
    }


def test_random_components_are_reproducible_from_the_seed():
    first, again = resolve_components("random:10", 3), resolve_components("random:10", 3)
    other = resolve_components("random:10", 4)
    assert first == again
    assert first != other
    assert len(first) == 10
    assert len({spec["type"] for spec in first}) > 1


def test_presets_are_not_mutated_by_resolution():
    specs = resolve_components("NC2")
    specs[0]["init_std"] = 99.0
    assert PRESETS["NC2"][0]["init_std"] == 0.3


@pytest.mark.parametrize(
    "components, match",
    [
        ("NOPE", "not a known preset"),
        ([], "empty"),
        ([{"type": "beta"}], r"\[0\].type is unknown"),
        ([{"init_std": 1.0}], r"\[0\].type is missing"),
        ([{"type": "categorical", "n_bins": 1}], r"n_bins must be an integer >= 2"),
        ([{"type": "categorical", "n_bins": 2.5}], r"n_bins must be an integer >= 2"),
        ([{"type": "gaussian", "init_std": 0.0}], r"init_std must be a positive"),
        ([{"type": "gaussian", "init_std": -1.0}], r"init_std must be a positive"),
        ([{"type": "kumaraswamy", "init_concentration": 0.1}], r"init_concentration must exceed"),
        ([{"type": "gaussian", "net_arch": [0]}], r"net_arch must be a list of positive"),
        ([{"type": "gaussian", "activation": "swish"}], r"activation is unknown"),
        ([{"type": "gaussian", "learning_rate": 0}], r"learning_rate must be a positive"),
        ([{"type": "gaussian", "n_bins": 3}], r"does not take"),
        ([{"type": "gaussian", "kl_bounds": {"logits": 0.1}}], r"kl_bounds.logits is not a parameter"),
        ([{"type": "gaussian", "distractor": True}], r"only distractors"),
        ("random:x", "positive integer K"),
        (42, "preset name or a list"),
    ],
)
def test_bad_specs_name_the_field(components, match):
    with pytest.raises(ValueError, match=match):
        resolve_components(components)
