"""Bad input to a console script ends it with one line on stderr that names the problem and exit status 2:
a scenario (or trim) file with an unknown key, a wrong type, an out-of-range value or text that does not
parse, and a file that does not exist."""

import shutil
import subprocess
import sys
from pathlib import Path

import pytest

from aerobat_drake.config import ConfigError
from aerobat_drake_scripts import banking_turn, campaign, flap, identify_prediction_model, trim
from aerobat_drake_scripts.cli import BAD_INPUT_STATUS, command

SCENARIO_SCRIPTS = {"aerobat-banking-turn": banking_turn, "aerobat-flap": flap, "aerobat-trim": trim}

BAD_SCENARIOS = {  # file text, what the message must name
    "unknown key": ("plant: {time_stepp: 1.0e-4}\n", "scenario.plant.time_stepp is not a known field"),
    "wrong type": ("duration: fast\n", "scenario.duration = 'fast' is invalid: must be a number"),
    "out of range": ("generator: {frequency: -10.0}\n", "scenario.generator.frequency = -10.0 is invalid"),
    "nested out of range": ("regulators: {l3b_stroke: [0.02, 0.006]}\n", "scenario.regulators.l3b_stroke"),
    "not YAML": ("plant: {time_step: [1.0e-4\n", "does not parse: expected ',' or ']'"),
    "unknown controller": ("controller: !Autopilot {gain: 1.0}\n",
                           "scenario.controller has the tag !Autopilot, which is none of the choices"),
    "another controller's field": ("controller: !Collocation {horizon: 5}\n",
                                   "scenario.controller.horizon is not a known field"),
}

BAD_CAMPAIGNS = {  # file text (the base scenario beside it), what the message must name
    "unknown key": ("seed: 3\n", "campaign.seed is not a known field"),
    "unknown scenario field": ("variations: {grid: {disturbances.gust.amplitud: [0.5]}}\n",
                               "campaign.variations.grid.disturbances.gust.amplitud[0]: "
                               "scenario.disturbances.gust.amplitud is not a known field"),
    "out of range": ("variations: {grid: {disturbances.gust.amplitude: [0.5, -1.0]}}\n",
                     "campaign.variations.grid.disturbances.gust.amplitude[1]: "
                     "scenario.disturbances.gust.amplitude = -1.0 is invalid"),
    "bad choice in a case": ("variations: {cases: [{}, {regulator_faults.stuck_regulator: left_l9}]}\n",
                             "campaign.variations.cases[1]: scenario.regulator_faults.stuck_regulator = 'left_l9' "
                             "is invalid: must be one of"),
    "wrong type": ("duration: short\n", "campaign.duration: scenario.duration = 'short' is invalid: must be a number"),
    "empty interval": ("variations: {random: {samples: 3, fields: {disturbances.gust.start: {uniform: [2.0, 1.0]}}}}\n",
                       "campaign.variations.random.fields.disturbances.gust.start.uniform = [2.0, 1.0] is invalid"),
    "no samples": ("variations: {random: {samples: 0, fields: {disturbances.gust.start: {uniform: [1.0, 2.0]}}}}\n",
                   "campaign.variations.random.samples = 0 is invalid: must be an integer in [1, 10000]"),
    "bad seeds": ("seeds: [1, 1]\n", "campaign.seeds = [1, 1] is invalid"),
    "set twice": ("seeds: 2\nvariations: {grid: {sensor_noise.seed: [4]}}\n",
                  "campaign.seeds and campaign.variations.grid both set sensor_noise.seed"),
    "missing base": ("base_scenario: nowhere.yaml\n", "campaign.base_scenario = 'nowhere.yaml' is invalid"),
    "bad base": ("base_scenario: base.yaml\n", "campaign.base_scenario: scenario.duration = -1.0 is invalid"),
    "not YAML": ("variations: {grid: [\n", "does not parse"),
}

BAD_TRIMS = {
    "missing entry": ('{"speed": 0.7, "regulator_lengths": [0.006, 0.011, 0.0096]}', "trim.pitch is missing"),
    "wrong type": ('{"speed": "fast", "pitch": 0.2, "regulator_lengths": [0.006, 0.011, 0.0096]}',
                   "trim.speed = 'fast' is invalid: must be a number"),
    "wrong length": ('{"speed": 0.7, "pitch": 0.2, "regulator_lengths": [0.006]}',
                     "trim.regulator_lengths = [0.006] is invalid: must be a list of 3 numbers"),
    "not JSON": ('{"speed": 0.7,', "does not parse"),
}


def single_error_line(capsys) -> str:
    """The one line the program wrote to stderr (and nothing else)."""
    lines = capsys.readouterr().err.splitlines()
    assert len(lines) == 1, lines
    assert ": error: " in lines[0]
    return lines[0]


def run_main(main, argv) -> int:
    with pytest.raises(SystemExit) as exit_info:
        main(argv)
    return exit_info.value.code


@pytest.mark.parametrize("case", BAD_SCENARIOS)
@pytest.mark.parametrize("program", SCENARIO_SCRIPTS)
def test_a_bad_scenario_file_gives_one_line_naming_the_field_and_status_2(program, case, tmp_path, capsys):
    text, expected = BAD_SCENARIOS[case]
    scenario = tmp_path / "bad.yaml"
    scenario.write_text(text)
    out = tmp_path / "out"
    assert run_main(SCENARIO_SCRIPTS[program].main, ["--scenario", str(scenario), "--out", str(out)]) == 2
    line = single_error_line(capsys)
    assert expected in line and str(scenario) in line
    assert not out.exists()  # it stopped before running anything


@pytest.mark.parametrize("case", BAD_CAMPAIGNS)
def test_a_bad_campaign_file_gives_one_line_naming_the_field_before_any_flight(case, tmp_path, capsys):
    text, expected = BAD_CAMPAIGNS[case]
    (tmp_path / "base.yaml").write_text("duration: -1.0\n")
    path = tmp_path / "bad_campaign.yaml"
    path.write_text(text)
    out = tmp_path / "out"
    assert run_main(campaign.main, ["--campaign", str(path), "--out", str(out)]) == 2
    line = single_error_line(capsys)
    assert expected in line and str(path) in line
    assert not out.exists()  # no flight started


@pytest.mark.parametrize("program", SCENARIO_SCRIPTS)
def test_a_missing_scenario_file_gives_one_line_naming_the_path_and_status_2(program, tmp_path, capsys):
    missing = tmp_path / "no_such_scenario.yaml"
    assert run_main(SCENARIO_SCRIPTS[program].main, ["--scenario", str(missing), "--out", str(tmp_path / "o")]) == 2
    assert single_error_line(capsys).endswith(f"error: {missing}: No such file or directory")


def test_a_folder_given_as_the_scenario_gives_one_line_and_status_2(tmp_path, capsys):
    assert run_main(trim.main, ["--scenario", str(tmp_path), "--out", str(tmp_path / "trim.json")]) == 2
    assert single_error_line(capsys).endswith(f"error: {tmp_path}: Is a directory")


def test_an_inconsistent_scenario_found_while_building_gives_one_line_and_status_2(tmp_path, capsys):
    scenario = tmp_path / "welded.yaml"
    scenario.write_text("plant: {mount: welded}\n")  # with the default control: true
    argv = ["--scenario", str(scenario), "--duration", "0.01", "--out", str(tmp_path / "o"), "--no-replay"]
    assert run_main(banking_turn.main, argv) == 2
    assert "scenario.control needs a body that can rotate" in single_error_line(capsys)


@pytest.mark.parametrize("case", BAD_TRIMS)
def test_identification_with_a_bad_trim_file_gives_one_line_and_status_2(case, tmp_path, capsys):
    text, expected = BAD_TRIMS[case]
    path = tmp_path / "trim.json"
    path.write_text(text)
    output = tmp_path / "model.json"
    assert run_main(identify_prediction_model.main, ["--trim", str(path), "--out", str(output)]) == 2
    line = single_error_line(capsys)
    assert expected in line and str(path) in line
    assert not output.exists()


def test_identification_with_a_missing_trim_file_gives_one_line_and_status_2(tmp_path, capsys):
    missing = tmp_path / "no_trim.json"
    assert run_main(identify_prediction_model.main, ["--trim", str(missing), "--out", str(tmp_path / "m.json")]) == 2
    assert single_error_line(capsys).endswith(f"error: {missing}: No such file or directory")


def test_identification_with_too_few_samples_gives_one_line_and_status_2(tmp_path, capsys):
    assert run_main(identify_prediction_model.main, ["--samples", "10", "--out", str(tmp_path / "m.json")]) == 2
    assert "identification.samples_per_cycle = 10 is invalid" in single_error_line(capsys)


def test_the_installed_entry_point_exits_2_with_one_line(tmp_path):
    program = shutil.which("aerobat-banking-turn", path=str(Path(sys.executable).parent)) or \
        shutil.which("aerobat-banking-turn")
    if program is None:
        pytest.skip("aerobat-banking-turn is not installed (pip install -e .)")
    scenario = tmp_path / "bad.yaml"
    scenario.write_text("plant:\n  time_step: 1.0e-4\n  wing: 3\n")
    result = subprocess.run([program, "--scenario", str(scenario), "--out", str(tmp_path / "o")],
                            capture_output=True, text=True, timeout=120)
    assert result.returncode == BAD_INPUT_STATUS
    (line,) = result.stderr.splitlines()
    assert line.startswith("aerobat-banking-turn: error: scenario.plant.wing is not a known field")
    assert line.endswith(f" in {scenario}")


def test_rendering_without_graphviz_gives_one_line_with_the_install_hint(monkeypatch, tmp_path, capsys):
    from aerobat_drake_scripts import render_diagrams

    monkeypatch.setattr(shutil, "which", lambda name, *args, **kwargs: None)
    assert run_main(render_diagrams.main, ["--out", str(tmp_path)]) == 2
    assert "apt-get install graphviz" in single_error_line(capsys)
    assert not any(tmp_path.iterdir())  # nothing was written


# ----- the decorator itself
def test_command_collapses_a_message_into_one_line_under_the_programs_name(monkeypatch, capsys):
    monkeypatch.setattr(sys, "argv", ["/somewhere/bin/aerobat-flap", "--scenario", "x.yaml"])

    @command
    def main(argv=None):
        raise ConfigError("scenario.duration = -1.0 is invalid:\n  must be a finite number > 0")

    assert run_main(main, []) == 2
    assert capsys.readouterr().err == \
        "aerobat-flap: error: scenario.duration = -1.0 is invalid: must be a finite number > 0\n"


def test_command_passes_results_and_other_errors_through():
    @command
    def works(argv=None):
        return argv

    @command
    def fails(argv=None):
        raise RuntimeError("a bug keeps its traceback")

    assert works(["a"]) == ["a"]
    assert works.__name__ == "works"
    with pytest.raises(RuntimeError, match="a bug"):
        fails([])


def test_a_bad_option_value_is_a_usage_error_with_status_2(capsys):
    from aerobat_drake_scripts import flight_envelope

    assert run_main(flight_envelope.main, ["--samples", "0"]) == 2
    assert capsys.readouterr().err.splitlines()[-1].endswith("error: --samples 0 is invalid: must be >= 1")
