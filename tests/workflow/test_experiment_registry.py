"""The experiment registry describes itself: the command's help, the README's command row and the paper's entries
follow it."""

from pathlib import Path

import yaml
from click.testing import CliRunner

from pipeline.cli import cli
from pipeline.workflow.experiments import EXPERIMENTS, Experiment
from pipeline.workflow.paper_figures import PAPER_TABLES, paper_of

README = Path(__file__).resolve().parents[2] / "README.md"


def _squeezed(text: str) -> str:
    return "".join(text.split())  # click rewraps the help, breaking lines at spaces and hyphens


def test_the_readme_row_lists_exactly_the_registry_experiments_in_order():
    row = next(line for line in README.read_text().splitlines() if line.startswith("| `calibpipe experiment "))
    assert row.removeprefix("| `calibpipe experiment ").split(" ", 1)[0].split("\\|") == list(EXPERIMENTS)


def test_the_command_help_names_every_experiment_with_its_table_and_summary():
    result = CliRunner().invoke(cli, ["experiment", "--help"], prog_name="calibpipe")
    shown = _squeezed(result.output)
    assert result.exit_code == 0 and _squeezed("{" + "|".join(EXPERIMENTS) + "}") in shown
    assert all(_squeezed(f"{e.name} (Table {e.table}: {e.summary})") in shown for e in EXPERIMENTS.values())


def test_the_paper_has_an_entry_for_exactly_the_experiments_with_a_table_number():
    numbered = [e for e in EXPERIMENTS.values() if e.table is not None]
    assert list(yaml.safe_load(PAPER_TABLES.read_text())) == [e.name for e in numbered]
    assert len({e.table for e in numbered}) == len(numbered)  # one experiment per table of the paper
    assert paper_of(Experiment("ours", "ours alone", "chain", (), ())) is None
