"""`make_belief`: the one place a config's scene belief is built."""

import pytest

from activescout.belief.factory import make_belief
from activescout.belief.ground_truth import GroundTruthMap
from activescout.episode.loop import world_for


@pytest.fixture(scope="module")
def world(small_city):
    from conftest import tiny_episode

    return world_for(tiny_episode(), small_city)


def test_a_gt_policy_plans_over_the_known_map_at_the_visibility_resolution(world, tiny_config):
    belief = make_belief(tiny_config, world)
    assert isinstance(belief, GroundTruthMap) and belief.world is world
    assert belief.visibility_intrinsics.width_px == tiny_config.visibility_px == 32
    assert belief.n_yaws == tiny_config.n_yaws and belief.metric_names == ()
    default = make_belief(tiny_config.override(visibility_px=0), world)
    assert default.visibility_intrinsics == world.visibility_intrinsics


def test_the_nerf_belief_takes_the_profiles_steps_unless_told(world, tiny_config):
    from activescout.nerf import get_profile

    config = tiny_config.override(policy="nerf-mi", nerf_profile="tiny", device="cpu")
    assert make_belief(config, world).steps_per_phase == get_profile("tiny").steps_per_phase
    belief = make_belief(config.override(nerf_steps=7), world)
    assert belief.steps_per_phase == 7
    assert "psnr_db" in belief.metric_names


def test_the_pretraining_flight_trains_the_episodes_nerf_with_its_own_steps(world, tiny_config):
    from activescout.nerf import get_profile

    config = tiny_config.override(policy="nerf-map", nerf_profile="tiny", device="cpu",
                                  nerf_steps=5, pretrain_steps=1)
    belief = make_belief(config, world)
    flight = make_belief(config.pretrain_config, world, continues=belief)
    assert flight.nerf is belief.nerf  # one ensemble learns in both
    assert flight.steps_per_phase == get_profile("tiny").steps_per_phase  # 0: the profile's
    assert belief.steps_per_phase == 5  # the episode's own, untouched
    told = config.override(pretrain_nerf_steps=3).pretrain_config
    assert make_belief(told, world, continues=belief).steps_per_phase == 3
    with pytest.raises(TypeError, match="continues a NeRF belief"):
        make_belief(config, world, continues=make_belief(tiny_config, world))
