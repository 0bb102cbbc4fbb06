"""Method specs, seeds and the bench's statistics: parsed and computed as documented."""

from __future__ import annotations

import pytest

from simpact.bench.spec import BenchConfig, parse_method, parse_methods, parse_seeds
from simpact.bench.stats import mean_sd, wilson_interval
from simpact.errors import ConfigError, RegistryError


def test_a_k_variant_sets_k_and_k_max_as_simpact_plan_does():
    """``simpact:k=3`` means K = 3 initial proposals and K_max = K + 3, as ``simpact plan --k 3``."""
    m = parse_method("simpact:k=3")
    assert (m.variant, m.label, m.slug) == ("simpact", "simpact:k=3", "simpact_k3")
    assert m.planner_fields() == {"variant": "simpact", "k": 3, "k_max": 6}
    assert parse_method("simpact:k=3,k_max=4").planner_fields()["k_max"] == 4


def test_commas_before_key_value_pairs_continue_a_method():
    """A comma-separated method list keeps a method's own options together."""
    ms = parse_methods("simpact,simpact:k=3,k_max=5,no_sampler,cem")
    assert [m.label for m in ms] == ["simpact", "simpact:k=3,k_max=5", "no_sampler", "cem"]


def test_unknown_variants_and_keys_are_refused_with_the_valid_ones():
    with pytest.raises(RegistryError, match="no_optimizer"):
        parse_method("simpakt")
    with pytest.raises(ConfigError, match="k, k_max, seed"):
        parse_method("simpact:temperature=1")


def test_seed_ranges_and_lists_keep_their_order_without_repeats():
    assert parse_seeds("1000-1002,7,1001") == (1000, 1001, 1002, 7)
    with pytest.raises(ConfigError):
        parse_seeds("a-b")


def test_the_configuration_hash_ignores_how_many_processes_roll_out():
    """Resuming with another --workers is the same trial; another K is not."""

    def spec(methods, rollout_workers):
        return BenchConfig(
            tasks=("pivoting",), methods=parse_methods(methods), seeds=(100,), rollout_workers=rollout_workers
        ).trial_specs()[0]

    assert spec("simpact", 1).config_hash() == spec("simpact", 4).config_hash()
    assert spec("simpact", 1).config_hash() != spec("simpact:k=3", 1).config_hash()


def test_shared_planner_options_reach_every_trial_and_a_methods_own_override_wins():
    """--max-calls for every method; simpact:k=3 keeps its K; concurrency, like workers, is not configuration."""

    def specs(**planner):
        return BenchConfig(
            tasks=("pivoting",), methods=parse_methods("simpact,simpact:k=3"), seeds=(100,), planner=planner
        ).trial_specs()

    a, b = specs(max_calls=40, k=7)
    assert (a.planner["max_calls"], a.planner["k"], b.planner["max_calls"], b.planner["k"]) == (40, 7, 40, 3)
    assert specs(concurrency=1)[0].config_hash() == specs(concurrency=8)[0].config_hash()
    assert specs(max_calls=40)[0].config_hash() != specs(max_calls=41)[0].config_hash()


@pytest.mark.parametrize(
    "s, n, lo, hi", [(0, 10, 0.0, 0.27753), (10, 10, 0.72247, 1.0), (5, 10, 0.23659, 0.76341), (1, 3, 0.06149, 0.79234)]
)
def test_the_wilson_interval_matches_the_closed_form_at_95_percent(s, n, lo, hi):
    """Reference values as statsmodels proportion_confint(s, n, method="wilson") gives them (0/10: 0 to 0.2775)."""
    a, b = wilson_interval(s, n)
    assert a == pytest.approx(lo, abs=5e-5) and b == pytest.approx(hi, abs=5e-5)


def test_mean_and_sample_spread():
    assert mean_sd([1.0, 2.0, 3.0]) == (2.0, 1.0)
    assert mean_sd([4.0]) == (4.0, 0.0)


@pytest.mark.parametrize("n", range(1, 60))
def test_the_wilson_interval_is_exactly_zero_at_no_successes_and_exactly_one_at_all(n):
    """10/10 gave an upper bound of 0.9999999999999999, and the report's error bar below 1.0 a negative length,
    which matplotlib refuses: the rigid acceptance bench died writing its report after its last trial."""
    assert wilson_interval(0, n)[0] == 0.0 and wilson_interval(n, n)[1] == 1.0
