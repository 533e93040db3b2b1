import pytest
from torch import nn

from sb3_hmp.hmp.component_specs import resolve_components
from sb3_hmp.zoo.hyperparams_file import evaluate_cli_hyperparams
from sb3_hmp.zoo.variants import apply_overrides, load_variants, to_literal, variant_of


def test_shipped_variants_cover_the_paper_studies():
    variants = load_variants("zoo_configs/hmp_variants.yml")
    for name in ("mpo", "rhpo", "nc2", "nc9", "nkcd", "random10", "n0.3", "c2", "c9", "n", "k", "c", "d"):
        assert name in variants
    rows = {
        "std": [("init_std", value) for value in (0.3, 1.0, 3.0)],
        "arch": [("net_arch", value) for value in ([20], [200], [200, 200])],
        "act": [("activation", value) for value in ("elu", "leaky_relu", "tanh")],
        "lr": [("learning_rate", value) for value in (2e-5, 2e-4, 2e-3)],
    }
    singles = {"std": ["std0.3", "std1.0", "std3.0"], "arch": ["arch20", "arch200", "arch200x200"]}
    singles |= {"act": ["elu", "leaky_relu", "tanh"], "lr": ["lr2e-5", "lr2e-4", "lr2e-3"]}
    for row, settings in rows.items():
        mixture = resolve_components(variants[f"{row}_mix"]["policy_kwargs"]["components"])
        assert [spec[key] for spec, (key, _) in zip(mixture, settings, strict=True)] == [value for _, value in settings]
        for name, (key, value) in zip(singles[row], settings, strict=True):
            (single,) = resolve_components(variants[name]["policy_kwargs"]["components"])
            assert single["type"] == "gaussian"
            assert single[key] == value


def test_overrides_merge_policy_kwargs_key_by_key():
    entry = {"learning_rate": 1e-3, "policy_kwargs": "dict(components='NKCD', critic_net_arch=[64])"}
    merged = apply_overrides(entry, {"batch_size": 8, "policy_kwargs": {"components": "NC2"}}, "v")
    assert merged == {"learning_rate": 1e-3, "batch_size": 8, "policy_kwargs": {"components": "NC2", "critic_net_arch": [64]}}
    assert entry["policy_kwargs"] == "dict(components='NKCD', critic_net_arch=[64])"


def test_literals_survive_rl_zoos_store_dict():
    value = {"components": [{"type": "gaussian", "net_arch": (20,)}], "critic_activation_fn": nn.Tanh, "x": None}
    assert evaluate_cli_hyperparams([f"policy_kwargs:{to_literal(value)}"])["policy_kwargs"] == value
    with pytest.raises(ValueError, match="cannot pass"):
        to_literal(object())


def test_variant_names_come_from_the_algorithm_name():
    assert variant_of("hmp_nc2") == "nc2"
    assert variant_of("hmp") is None
    assert variant_of("sac") is None


def test_bad_variant_files_are_reported(tmp_path, monkeypatch):
    monkeypatch.delenv("SB3_HMP_VARIANTS", raising=False)
    with pytest.raises(ValueError, match="does not exist"):
        load_variants(tmp_path / "none.yml")
    monkeypatch.setenv("SB3_HMP_VARIANTS", str(tmp_path / "none.yml"))
    with pytest.raises(ValueError, match="SB3_HMP_VARIANTS"):
        load_variants()
    bad = tmp_path / "bad.yml"
    bad.write_text("NC2:\n  policy_kwargs: {components: NC2}\n")
    with pytest.raises(ValueError, match="lower case"):
        load_variants(bad)
    bad.write_text("nc2: 3\n")
    with pytest.raises(ValueError, match="must be a mapping"):
        load_variants(bad)


def test_no_default_file_means_no_variants(tmp_path, monkeypatch):
    monkeypatch.delenv("SB3_HMP_VARIANTS", raising=False)
    monkeypatch.chdir(tmp_path)
    assert load_variants() == {}
