"""Tests for the run configuration (led_ros.config): YAML loading, strict keys and types, validation."""

from __future__ import annotations

import dataclasses
from pathlib import Path

import pytest
import yaml

from led_ros.cli import main
from led_ros.config import (
    CONDITIONS,
    PAPER_CONDITIONS,
    TASKS,
    EDConfig,
    RunConfig,
    SelectionConfig,
    XNESConfig,
    from_dict,
    is_path,
    load_run_config,
)
from led_ros.errors import UsageError
from led_ros.reproduce.campaign import FULL, QUICK, config_file, job_config, plan
from led_ros.tasks import paper_tasks
from led_ros.tasks.exploration.world import ExplorationConfig

REPO = Path(__file__).resolve().parents[1]
DEFAULT_YAML = REPO / "config" / "exploration.yaml"


def field_names(cls) -> list[str]:
    return [f.name for f in dataclasses.fields(cls)]


# --- the shipped default file -------------------------------------------------------------------

def test_default_yaml_is_the_paper_setup():
    config = load_run_config(DEFAULT_YAML, {})
    # The file documents the defaults: loading it changes nothing.
    assert config == RunConfig()
    assert config.task == "exploration"
    assert config.iterations == 500
    assert config.hidden == 6
    assert config.world.trials_per_evaluation == 25
    assert config.world.trial_steps == 1500
    assert config.xnes.initial_candidates == 100
    assert config.demonstration.learning_rate == 0.2
    assert config.selection == SelectionConfig(candidates=10, trials=100)


def test_choices_are_the_spec_ones():
    assert TASKS == ("exploration", "positioning", "avoidance") and paper_tasks() == TASKS[:2]
    assert PAPER_CONDITIONS == ("e", "d-offline", "d-online", "ed")
    assert CONDITIONS == PAPER_CONDITIONS + ("d-then-e",)


def test_defaults_of_the_readings_follow_the_study():
    """The readings of issue 9 exist; ed.accumulation's default is the study's choice (sequential,
    docs/choices.md), in RunConfig and in both shipped configs; the rest stay literal."""
    config = load_run_config(None, {})
    assert config.ed.accumulation == "sequential"
    assert {load_run_config(task, {}).ed.accumulation for task in paper_tasks()} == {"sequential"}
    assert config.xnes.utility == "paper"
    assert config.ed.trials == 0
    assert (config.d_then_e.split, config.d_then_e.demonstration) == (0.5, "offline")


# --- loading and overrides ----------------------------------------------------------------------

def test_tiny_file_and_overrides(tiny_config):
    config = load_run_config(tiny_config, {"condition": "d-online", "seed": 7, "iterations": None})
    assert config.condition == "d-online"
    assert config.seed == 7
    assert config.iterations == 3  # None overrides nothing
    assert config.xnes.initial_candidates == 8
    assert config.xnes.eta_cov == XNESConfig().eta_cov  # unspecified nested keys keep defaults
    assert config.world.trial_steps == 60
    assert config.world.trials_per_evaluation == 3
    assert config.world.n_cylinders == ExplorationConfig().n_cylinders
    assert config.selection == SelectionConfig(candidates=3, trials=4)


def test_command_line_overrides_beat_the_file(write_yaml):
    path = write_yaml("c.yaml", {"seed": 3, "iterations": 9, "condition": "e"})
    config = load_run_config(path, {"seed": 11, "iterations": 2})
    assert (config.seed, config.iterations, config.condition) == (11, 2, "e")


def test_no_file_gives_defaults_plus_overrides():
    assert load_run_config(None, {"seed": 5}) == dataclasses.replace(RunConfig(), seed=5)


def test_empty_file_gives_defaults(write_yaml):
    assert load_run_config(write_yaml("empty.yaml", ""), {}) == RunConfig()


def test_resolved_round_trips_through_yaml(write_yaml):
    config = load_run_config(None, {"condition": "d-offline", "seed": 4, "hidden": 5})
    resolved = config.resolved()
    # Every field, nested ones included, is written out.
    assert list(resolved) == field_names(RunConfig)
    assert list(resolved["world"]) == field_names(ExplorationConfig)
    assert list(resolved["ed"]) == field_names(EDConfig)
    assert "wall_knots_mm" in resolved["world"]["ir"]
    path = write_yaml("resolved.yaml", yaml.safe_dump(resolved, sort_keys=False))
    again = load_run_config(path, {})
    assert again == config  # lists come back as the tuples the dataclasses hold
    assert isinstance(again.world.ir_angles_deg, tuple)
    assert isinstance(again.world.ir.wall_knots_mm[0], tuple)


def test_integral_float_is_an_int_and_numbers_are_floats(write_yaml):
    config = load_run_config(write_yaml("c.yaml", {"iterations": 4.0, "demonstration": {"learning_rate": 1}}), {})
    assert config.iterations == 4 and isinstance(config.iterations, int)
    assert config.demonstration.learning_rate == 1.0 and isinstance(config.demonstration.learning_rate, float)


@pytest.mark.parametrize("value", ["paper", "authors-code", 0.01, 0])
def test_eta_cov_accepts_variants_and_numbers(write_yaml, value):
    config = load_run_config(write_yaml("c.yaml", {"xnes": {"eta_cov": value}}), {})
    assert config.xnes.eta_cov == value


def test_config_is_frozen():
    with pytest.raises(dataclasses.FrozenInstanceError):
        RunConfig().seed = 3  # type: ignore[misc]


# --- unknown keys ------------------------------------------------------------------------------

def test_unknown_top_level_key_names_it_and_the_valid_keys(write_yaml):
    with pytest.raises(UsageError) as info:
        load_run_config(write_yaml("c.yaml", {"iterations": 2, "nope": 1}), {})
    message = str(info.value)
    assert "nope" in message
    for name in field_names(RunConfig):
        assert name in message
    assert "\n" not in message


@pytest.mark.parametrize("section, cls", [("xnes", XNESConfig), ("ed", EDConfig), ("selection", SelectionConfig),
                                          ("world", ExplorationConfig)])
def test_unknown_nested_key_names_its_path_and_the_valid_keys(write_yaml, section, cls):
    with pytest.raises(UsageError) as info:
        load_run_config(write_yaml("c.yaml", {section: {"nope": 1}}), {})
    message = str(info.value)
    assert f"{section}.nope" in message
    for name in field_names(cls):
        assert name in message


def test_unknown_doubly_nested_key(write_yaml):
    with pytest.raises(UsageError, match=r"world\.ir\.nope"):
        load_run_config(write_yaml("c.yaml", {"world": {"ir": {"nope": 1}}}), {})


# --- wrong types and values --------------------------------------------------------------------

@pytest.mark.parametrize("data, key", [
    ({"iterations": "abc"}, "iterations"),
    ({"iterations": 2.5}, "iterations"),
    ({"iterations": True}, "iterations"),
    ({"seed": None}, "seed"),
    ({"xnes": 5}, "xnes"),
    ({"xnes": {"eta_ind": "fast"}}, "xnes.eta_ind"),
    ({"world": {"ir_angles_deg": "left"}}, "world.ir_angles_deg"),
    ({"world": {"demonstrator_left_sensors": [0, 1, 2]}}, "world.demonstrator_left_sensors"),
    ({"ed": {"demonstration": 3}}, "ed.demonstration"),
])
def test_wrong_types_name_the_key(write_yaml, data, key):
    with pytest.raises(UsageError) as info:
        load_run_config(write_yaml("c.yaml", data), {})
    assert key in str(info.value)


@pytest.mark.parametrize("data, key, choices", [
    ({"task": "foraging"}, "task", TASKS),
    ({"condition": "x"}, "condition", CONDITIONS),
    ({"ed": {"demonstration": "sideways"}}, "ed.demonstration", ("offline", "online")),
    ({"ed": {"special": "bonus"}}, "ed.special", ("extra", "replace")),
    ({"ed": {"special_rank": "first"}}, "ed.special_rank", ("always-second", "second-unless-first")),
    ({"ed": {"accumulation": "max"}}, "ed.accumulation", ("trial-mean", "sum", "mean")),
    ({"xnes": {"eta_cov": "huge"}}, "xnes.eta_cov", ("paper", "authors-code")),
])
def test_bad_choice_names_the_valid_choices(write_yaml, data, key, choices):
    with pytest.raises(UsageError) as info:
        load_run_config(write_yaml("c.yaml", data), {})
    message = str(info.value)
    assert key in message
    for choice in choices:
        assert choice in message


@pytest.mark.parametrize("data, key", [
    ({"iterations": 0}, "iterations"),
    ({"iterations": -3}, "iterations"),
    ({"hidden": 0}, "hidden"),
    ({"threads": 0}, "threads"),
    ({"xnes": {"initial_candidates": 0}}, "xnes.initial_candidates"),
    ({"xnes": {"popsize": 1}}, "xnes.popsize"),
    ({"xnes": {"popsize": -2}}, "xnes.popsize"),
    ({"xnes": {"eta_ind": 0}}, "xnes.eta_ind"),
    ({"xnes": {"eta_cov": -0.1}}, "xnes.eta_cov"),
    ({"demonstration": {"learning_rate": 0}}, "demonstration.learning_rate"),
    ({"selection": {"candidates": 0}}, "selection.candidates"),
    ({"selection": {"trials": 0}}, "selection.trials"),
    ({"world": {"trial_steps": 0}}, "trial_steps"),
    ({"world": {"trials_per_evaluation": 0}}, "trials_per_evaluation"),
    ({"world": {"sensor_noise": 2.0}}, "sensor_noise"),
    ({"world": {"dt": 0}}, "dt"),
])
def test_out_of_range_values_name_the_key(write_yaml, data, key):
    with pytest.raises(UsageError) as info:
        load_run_config(write_yaml("c.yaml", data), {})
    assert key in str(info.value)


def test_override_values_are_validated_too():
    with pytest.raises(UsageError, match="iterations"):
        load_run_config(None, {"iterations": 0})
    with pytest.raises(UsageError, match="condition"):
        load_run_config(None, {"condition": "nope"})


def test_from_dict_builds_nested_dataclasses():
    config = from_dict(RunConfig, {"xnes": {"popsize": 20}, "world": {"ir": {"wall_exponent": 6}}})
    assert isinstance(config.xnes, XNESConfig) and config.xnes.popsize == 20
    assert config.world.ir.wall_exponent == 6
    assert config.world.ir.cylinder_exponent == ExplorationConfig().ir.cylinder_exponent


# --- files that are not good YAML mappings -------------------------------------------------------

def test_missing_file(tmp_path):
    with pytest.raises(UsageError, match="cannot read config"):
        load_run_config(tmp_path / "absent.yaml", {})


def test_directory_instead_of_file(tmp_path):
    with pytest.raises(UsageError, match="cannot read config"):
        load_run_config(tmp_path, {})


def test_malformed_yaml(write_yaml):
    path = write_yaml("bad.yaml", "iterations: [1, 2\nxnes: {\n")
    with pytest.raises(UsageError) as info:
        load_run_config(path, {})
    assert "not valid YAML" in str(info.value)
    assert str(path) in str(info.value)
    assert "\n" not in str(info.value)


@pytest.mark.parametrize("text", ["- 1\n- 2\n", "just a string\n", "42\n"])
def test_yaml_that_is_not_a_mapping(write_yaml, text):
    with pytest.raises(UsageError, match="must be a mapping"):
        load_run_config(write_yaml("list.yaml", text), {})


@pytest.mark.parametrize("tag", ["!!python/object/apply:os.system", "!!python/object/new:os.system"])
def test_python_tags_are_refused_and_never_run(tmp_path, write_yaml, tag):
    marker = tmp_path / "pwned"
    for text in (f'{tag} ["touch {marker}"]\n', f'iterations: {tag} ["touch {marker}"]\n'):
        with pytest.raises(UsageError, match="not valid YAML"):
            load_run_config(write_yaml("evil.yaml", text), {})
    assert not marker.exists()


def test_binary_config_file_is_a_usage_error(tmp_path):
    path = tmp_path / "binary.yaml"
    path.write_bytes(bytes(range(256)))
    with pytest.raises(UsageError, match="binary.yaml"):
        load_run_config(path, {})


NON_FINITE = [("xnes", "eta_ind", ".inf"), ("xnes", "eta_cov", ".inf"), ("demonstration", "learning_rate", ".inf"),
              ("ed", "learning_rate", ".nan"), ("world", "dt", ".inf"), ("world", "max_wheel_speed", "-.inf"),
              ("d_then_e", "split", ".nan")]


@pytest.mark.parametrize("section, key, value", NON_FINITE)
def test_non_finite_numbers_are_refused_before_anything_is_written(tmp_path, run_cli, section, key, value):
    config = tmp_path / "inf.yaml"
    config.write_text(f"{section}: {{{key}: {value}}}\n")
    with pytest.raises(UsageError, match=rf"{section}\.{key} must be a finite number"):
        load_run_config(config, {})
    out = tmp_path / "out"
    result = run_cli("train", "--config", config, "--iterations", "1", "--out", out)
    assert result.returncode == 2 and result.stderr.count("\n") == 1, result.stderr
    assert f"{section}.{key} must be a finite number" in result.stderr
    assert not out.exists()


@pytest.mark.parametrize("task", TASKS)
def test_every_default_number_is_finite(task):
    load_run_config(None, {"task": task}).validate()


def test_a_name_is_only_ever_the_shipped_config_whatever_the_working_directory_holds(tmp_path, monkeypatch):
    """Issue 28: with a positioning/ directory in the working directory, reproduce ran positioning
    on the defaults (ed.demonstration offline, not the shipped online).  A directory and a file of
    every form a name could take are planted; names still read the shipped configs, paths the
    user's files."""
    monkeypatch.chdir(tmp_path)
    (tmp_path / "positioning").mkdir()
    (tmp_path / "positioning.yaml").write_text("task: exploration\n")
    (tmp_path / "config").mkdir()
    (tmp_path / "config" / "positioning.yaml").write_text("task: exploration\n")
    (tmp_path / "exploration").write_text("task: positioning\n")
    shipped = load_run_config(REPO / "config" / "positioning.yaml", {})
    assert shipped.ed.demonstration == "online"  # what tells the shipped config from the defaults
    assert load_run_config("positioning", {}) == shipped
    assert load_run_config("exploration", {}) == load_run_config(DEFAULT_YAML, {})
    for budget in (QUICK, FULL):  # reproduce's and study's runs, with their real budgets
        jobs = [job for job in plan(budget) if job.task == "positioning"]
        assert jobs and {config_file(job.task) for job in jobs} == {REPO / "config" / "positioning.yaml"}
        config = job_config(jobs[0], budget)
        assert (config.ed, config.world, config.selection.trials) == (
            shipped.ed, shipped.world, budget.selection_trials or shipped.selection.trials)
    # Given as a path, a file of the user's is read.
    assert load_run_config("positioning.yaml", {}).task == "exploration"
    assert load_run_config("config/positioning.yaml", {}).task == "exploration"
    assert load_run_config("./exploration", {}).task == "positioning"
    with pytest.raises(UsageError, match="no shipped config is named 'swimming' .*shipped: exploration, positioning"):
        load_run_config("swimming", {})
    # In process (no subprocess deadline to miss on a cold kernel cache), through the command line's parsing.
    assert main(["train", "--config", "positioning", "--iterations", "1", "--out", "r", "--quiet", "--seed", "3"]) == 0
    trained = yaml.safe_load((tmp_path / "r" / "config.yaml").read_text())
    assert trained == {**shipped.resolved(), "iterations": 1, "seed": 3}


def test_a_relative_path_that_names_nothing_here_is_looked_for_among_the_shipped_files(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    assert load_run_config("config/positioning.yaml", {}) == load_run_config(REPO / "config" / "positioning.yaml", {})
    assert load_run_config("exploration.yaml", {}) == load_run_config(DEFAULT_YAML, {})
    with pytest.raises(UsageError, match="cannot read config absent.yaml"):
        load_run_config("absent.yaml", {})


@pytest.mark.parametrize("value, path", [("positioning", False), ("exploration", False), ("swimming", False),
                                         ("./positioning", True), ("configs/mine", True), ("/abs/x", True),
                                         ("mine.yaml", True), ("mine.yml", True), ("mine.txt", False)])
def test_what_counts_as_a_path(value, path):
    assert is_path(value) is path
