"""The config object: the paper's defaults, validation, JSON round trip."""

from __future__ import annotations

import numpy as np
import pytest

from deformap.config import FLAT_KEYS, Config
from deformap.errors import ConfigError


def test_paper_defaults() -> None:
    c = Config()
    r = c.retrieval
    assert (r.pca_dim, r.code_bits, r.hamming_radius, r.bucket_cap, r.per_query) == (128, 20, 1, 100, 10)
    assert (r.seeds, c.paper.keep, c.paper.iterations) == (10, 10, 10)
    assert (c.paper.inconsistency_m, c.match_radius_m, c.loop_travel_m) == (1.0, 10.0, 100.0)
    assert c.top_x == (1, 2, 5, 10)


def test_round_trip() -> None:
    c = Config().replace(match_radius_m=5.0, top_x=(1, 3))
    assert Config.from_dict(c.to_dict()) == c


@pytest.mark.parametrize(
    ("field", "value"), [("pca_dim", 0), ("match_radius_m", -1.0), ("hamming_radius", 30), ("top_x", ())]
)
def test_invalid_values_name_the_field(field: str, value: object) -> None:
    with pytest.raises(ConfigError, match=FLAT_KEYS.get(field, field)):
        Config().replace(**{field: value})


def test_unknown_key() -> None:
    with pytest.raises(ConfigError, match="unknown field"):
        Config.from_dict({"radius": 3})


def test_retrieval_front_end_from_config() -> None:
    from deformap.retrieval import retrieve
    from deformap.testing.retrieval_data import planted_maps

    query, reference, _ = planted_maps(n_query=20, n_reference=300, dim=256, seed=0)
    by_config = retrieve(query, reference, Config().replace(retrieval="exact"))
    explicit = retrieve(query, reference, Config(), brute_force=True)
    hashed = retrieve(query, reference, Config())
    np.testing.assert_array_equal(by_config.pairs, explicit.pairs)
    assert by_config.candidates_compared == 20 * 300 and by_config.front_end == "exact"
    assert hashed.candidates_compared < 20 * 300 and hashed.front_end == "paper"
    with pytest.raises(ConfigError, match="'retrieval.front_end'.*'hash'"):
        retrieve(query, reference, Config().replace(retrieval="hash"))


def test_removed_knobs_read_at_their_old_default_and_fail_otherwise() -> None:
    assert Config.from_dict({"brute_force_retrieval": False, "robust_augment_rank": 0,
                             "robust_augment_quantile": 1.0, "merge_joint_rounds": 0}) == Config()
    with pytest.raises(ConfigError, match="'brute_force_retrieval': removed.*front_end.*exact"):
        Config.from_dict({"brute_force_retrieval": True})
    with pytest.raises(ConfigError, match="'merge_joint_rounds': removed"):
        Config.from_dict({"merge_joint_rounds": 2})
    # The merge's own acceptance test and loop sigma are gone (the matcher's verdict and loop
    # model decide): an earlier merge.json's config, flat or nested, reads at their old defaults.
    old_merge = {"loop_sigma_xy_m": 1.0, "min_loops": 30, "min_overlap_m": 100.0, "bin_loops": 3, "max_gap_m": 20.0,
                 "probability": 0.99, "max_heading_rad": 0.15, "hypotheses": 10, "max_loops": 500}
    assert Config.from_dict({"merge": old_merge}) == Config()
    assert Config.from_dict({"merge_min_overlap_m": 100.0, "merge_hypotheses": 10}) == Config()
    with pytest.raises(ConfigError, match="'merge_min_overlap_m': removed.*verdict"):
        Config.from_dict({"merge": {"min_overlap_m": 50.0}})
    with pytest.raises(ConfigError, match="'merge_loop_sigma_xy_m': removed.*robust.loop_sigma_xy_m"):
        Config.from_dict({"merge_loop_sigma_xy_m": 5.0})


def test_flat_keys_of_earlier_versions_map_to_their_sections() -> None:
    flat = {"retrieval": "exact", "seeds": 3, "keep": 4, "loop_sigma_xy_m": 2.0, "solver": "gtsam",
            "solver_max_iterations": 7, "robust_retrieval": None, "robust_solver": "gtsam",
            "merge_min_loops": 12, "ann_candidates": 30, "sequence_window": 5, "odometry_translation_noise": 0.02}
    c = Config.from_dict(flat)
    assert (c.retrieval.front_end, c.retrieval.seeds, c.paper.keep, c.loops.sigma_xy_m) == ("exact", 3, 4, 2.0)
    assert (c.solver.kind, c.solver.max_iterations, c.robust.front_end, c.robust.solver) == ("gtsam", 7, None, "gtsam")
    assert (c.merge.min_loops, c.retrieval.ann.candidates, c.retrieval.sequence.window) == (12, 30, 5)
    assert c.odometry.translation_noise == 0.02
    assert Config.from_dict(c.to_dict()) == c  # the nested form reads back
    assert set(FLAT_KEYS) >= {k for k in flat}
    # A section given as an object of some of its fields changes only those.
    assert Config().replace(robust={"solver": "gtsam"}).robust == Config().robust.replace(solver="gtsam")
    with pytest.raises(ConfigError, match="unknown field robust.sovler"):
        Config().replace(robust={"sovler": "gtsam"})


def test_config_has_at_most_twenty_top_level_fields() -> None:
    import dataclasses

    assert len(dataclasses.fields(Config)) <= 20


def test_odometry_noise_model_from_config() -> None:
    noise = Config().replace(odometry_translation_noise=0.02, odometry_rotation_noise_per_m=0.005).odometry
    # A 2 m straight step: sigma_xy = 0.02 * 2 = 0.04 m, sigma_theta = 0.005 * 2 + 0.01 * 0 = 0.01 rad.
    np.testing.assert_allclose(noise.sigmas(np.array([[2.0, 0.0, 0.0]])), [[0.04, 0.04, 0.01]])
