"""H-based truncated resampling (multi-sensor fusion RBPF paper, section 3.2)."""

import numpy as np
import pytest

from slamcore.engine.truncated_resampling import (
    TruncatedResampler,
    cumulative_share,
    truncation_head,
)


def test_cumulative_share_is_eq9_on_sorted_weights():
    weights = np.array([0.1, 0.4, 0.2, 0.3])
    order, share = cumulative_share(weights)
    assert order.tolist() == [1, 3, 2, 0]
    np.testing.assert_allclose(share, [0.4, 0.7, 0.9, 1.0])


def test_truncation_keeps_particles_below_half_and_the_one_reaching_it():
    weights = np.array([0.05, 0.30, 0.05, 0.15, 0.10, 0.05, 0.20, 0.10])
    order, head_end = truncation_head(weights)
    # sorted: 0.30 (H=.30), 0.20 (.50), 0.15 (.65) ... -> H reaches 1/2 at rank 1,
    # but the three heaviest are always kept, so the head is ranks 0..2.
    assert head_end == 2
    assert set(order[: head_end + 1].tolist()) == {1, 6, 3}


def test_truncation_head_extends_past_top_three_when_mass_is_flat():
    weights = np.full(10, 0.1)
    _, head_end = truncation_head(weights)
    assert head_end == 4  # H = 0.1, 0.2, 0.3, 0.4, 0.5 -> reaches 1/2 at rank 4


@pytest.mark.parametrize("variant", ["faithful", "corrected"])
def test_truncated_resampler_only_draws_from_the_head(variant):
    rng = np.random.default_rng(3)
    weights = rng.random(30) ** 4
    order, head_end = truncation_head(weights)
    head = set(order[: head_end + 1].tolist())
    for _ in range(20):
        parents = TruncatedResampler(variant)(weights, rng)
        assert parents.shape == (30,)
        assert set(parents.tolist()) <= head
        assert set(order[:3].tolist()) <= set(parents.tolist())


def test_corrected_variant_keeps_every_head_particle_with_enough_weight():
    weights = np.array([0.2, 0.2, 0.2, 0.2, 0.05, 0.05, 0.05, 0.05])
    rng = np.random.default_rng(0)
    parents = TruncatedResampler("corrected")(weights, rng)
    assert {0, 1, 2} <= set(parents.tolist())


def test_faithful_variant_can_lose_good_particles_between_top_three_and_a():
    weights = np.full(20, 0.05)
    lost = 0
    rng = np.random.default_rng(1)
    order, head_end = truncation_head(weights)
    for _ in range(50):
        parents = set(TruncatedResampler("faithful")(weights, rng).tolist())
        lost += len(set(order[: head_end + 1].tolist()) - parents)
    assert lost > 0


def test_unknown_variant_is_rejected():
    with pytest.raises(ValueError, match="variant"):
        TruncatedResampler("nope")
