"""The config object: the paper's defaults, validation, JSON round trip."""

from __future__ import annotations

import numpy as np
import pytest

from deformap.config import Config
from deformap.errors import ConfigError


def test_paper_defaults() -> None:
    c = Config()
    assert (c.pca_dim, c.code_bits, c.hamming_radius, c.bucket_cap, c.per_query) == (128, 20, 1, 100, 10)
    assert (c.seeds, c.keep, c.iterations) == (10, 10, 10)
    assert (c.inconsistency_m, c.match_radius_m, c.loop_travel_m) == (1.0, 10.0, 100.0)
    assert c.top_x == (1, 2, 5, 10)


def test_round_trip() -> None:
    c = Config(match_radius_m=5.0, top_x=(1, 3))
    assert Config.from_dict(c.to_dict()) == c


@pytest.mark.parametrize(
    ("field", "value"), [("pca_dim", 0), ("match_radius_m", -1.0), ("hamming_radius", 30), ("top_x", ())]
)
def test_invalid_values_name_the_field(field: str, value: object) -> None:
    with pytest.raises(ConfigError, match=field):
        Config(**{field: value})


def test_unknown_key() -> None:
    with pytest.raises(ConfigError, match="unknown field"):
        Config.from_dict({"radius": 3})


def test_retrieval_front_end_from_config() -> None:
    from deformap.retrieval import retrieve
    from deformap.testing.retrieval_data import planted_maps

    query, reference, _ = planted_maps(n_query=20, n_reference=300, dim=256, seed=0)
    by_config = retrieve(query, reference, Config(retrieval="exact"))
    explicit = retrieve(query, reference, Config(), brute_force=True)
    hashed = retrieve(query, reference, Config())
    np.testing.assert_array_equal(by_config.pairs, explicit.pairs)
    assert by_config.candidates_compared == 20 * 300 and by_config.front_end == "exact"
    assert hashed.candidates_compared < 20 * 300 and hashed.front_end == "paper"
    with pytest.raises(ConfigError, match="'retrieval'.*'hash'"):
        Config(retrieval="hash")


def test_the_old_brute_force_flag_is_read_as_retrieval() -> None:
    assert Config.from_dict({"brute_force_retrieval": True}).retrieval == "exact"
    assert Config.from_dict({"brute_force_retrieval": False}) == Config()
    assert "brute_force_retrieval" not in Config().to_dict()
    with pytest.raises(ConfigError, match="brute_force_retrieval.*true or false"):
        Config.from_dict({"brute_force_retrieval": "yes"})
    with pytest.raises(ConfigError, match="contradicts"):
        Config.from_dict({"brute_force_retrieval": True, "retrieval": "paper"})


def test_odometry_noise_model_from_config() -> None:
    noise = Config(odometry_translation_noise=0.02, odometry_rotation_noise_per_m=0.005).odometry_noise()
    # A 2 m straight step: sigma_xy = 0.02 * 2 = 0.04 m, sigma_theta = 0.005 * 2 + 0.01 * 0 = 0.01 rad.
    np.testing.assert_allclose(noise.sigmas(np.array([[2.0, 0.0, 0.0]])), [[0.04, 0.04, 0.01]])
