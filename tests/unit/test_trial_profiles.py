"""Trial-settings profiles (issue 8, item 5): "default" and the seed's Section V-A "paper" profile, named the same in
TrialSettings, the CLI and the job body."""

from __future__ import annotations

import pydantic
import pytest

from sim.errors import InvalidSettings
from sim.trial_settings import PROFILES, TrialSettings


def test_paper_profile_is_section_v_a():
    """Seed V-A: "we disabled the break-away function and set the target joint angles same as the ones used in the
    experiments" → break-away off, per-grasp targets on; everything else as the default."""
    paper, default = TrialSettings.profile("paper"), TrialSettings.profile("default")
    assert paper.breakaway is False and paper.use_grasp_targets is True
    assert default == TrialSettings() and default.breakaway is True and default.use_grasp_targets is False
    assert paper.replace(breakaway=True, use_grasp_targets=False) == default
    assert (
        TrialSettings.profile("paper", dt=0.0005).dt == 0.0005
        and TrialSettings.profile("paper", dt=0.0005).breakaway is False
    )
    with pytest.raises(InvalidSettings, match="unknown trial settings profile"):
        TrialSettings.profile("fast")


def test_profile_names_agree_across_the_layers():
    from service.cli.physics import PROFILES as CLI_PROFILES
    from worker.spec import TRIAL_PROFILES, JobSettings

    assert tuple(PROFILES) == CLI_PROFILES == TRIAL_PROFILES
    assert JobSettings().profile == "default" and JobSettings(profile="paper").profile == "paper"
    with pytest.raises(pydantic.ValidationError):
        JobSettings(profile="fast")


def test_worker_builds_the_jobs_profile_with_its_overrides():
    from worker.sim_inputs import evaluation_policy as _policy
    from worker.sim_inputs import trial_settings as _trial_settings

    s = _trial_settings({"profile": "paper", "trial": {"lift_height_m": 0.05}})
    assert s.breakaway is False and s.use_grasp_targets and s.lift_height_m == 0.05
    assert _trial_settings({}) == TrialSettings()  # jobs stored before profiles existed
    assert _policy({}, True).infeasible_as_failure is False
    assert _policy({"uncertainty": {"infeasible_as_failure": True}}, True).infeasible_as_failure is True


def test_cli_profile_and_approach_flags():
    import argparse

    from service.cli.physics import _add_trial_arguments, _trial_settings

    p = argparse.ArgumentParser()
    _add_trial_arguments(p)
    s = _trial_settings(p.parse_args(["--profile", "paper", "--approach-mm", "20"]))
    assert s.breakaway is False and s.approach_distance_m == pytest.approx(0.02)
    assert _trial_settings(p.parse_args([])) == TrialSettings()
