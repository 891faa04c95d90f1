"""The ``calibpipe`` command line: ``calibpipe [--config FILE] [--set K=V]... [--workdir DIR] [-v] [-q] COMMAND``.

User errors print one line ``error: ...`` and exit with 2 (usage and configuration) or 1 (runtime failures);
a traceback is printed only with ``-v``. Stage commands share ``--force`` (recompute this stage) and
``--dry-run`` (say what would run and why, change nothing); missing upstream stages run first.
"""

from __future__ import annotations

import logging
import sys
import traceback
from pathlib import Path

import click

from pipeline import config as config_module
from pipeline.errors import CalibpipeError, ConfigError, StageError
from pipeline.core.progress import set_quiet
from pipeline.workflow.runner import Pipeline

log = logging.getLogger("calibpipe")

REPO_CONFIGS = Path(__file__).resolve().parents[1] / "configs"
DEFAULT_WORKDIR = "calibpipe-work"
_verbose = False


class Session:
    """What the group options resolve to; built lazily so ``--help`` never loads anything."""

    def __init__(self, config_path: str | None, overrides: tuple[str, ...], workdir: str) -> None:
        self.config_path = resolve_config_path(config_path) if config_path else None
        self.overrides = overrides
        self.workdir = Path(workdir)
        self._config: config_module.Config | None = None

    @property
    def config(self) -> config_module.Config:
        if self._config is None:
            self._config = config_module.load_config(self.config_path, self.overrides)
        return self._config

    def pipeline(self) -> Pipeline:
        from stages import build_specs

        return Pipeline(self.config, self.workdir, build_specs(self.config))

    def run(self, targets: list[str], force: bool, dry_run: bool) -> dict[str, Path]:
        return self.pipeline().run(targets, force=targets if force else (), dry_run=dry_run)


def resolve_config_path(name: str) -> Path:
    """A config file path, or the name of one in ``configs/`` (``tiny`` -> ``configs/tiny.yaml``)."""
    path = Path(name)
    if path.is_file():
        return path
    for candidate in (Path("configs") / f"{name}.yaml", REPO_CONFIGS / f"{name}.yaml", REPO_CONFIGS / name):
        if candidate.is_file():
            return candidate
    known = sorted(p.stem for p in REPO_CONFIGS.glob("*.yaml")) if REPO_CONFIGS.is_dir() else []
    raise ConfigError(f"--config {name}: no such file (built-in configs: {', '.join(known) or 'none found'})")


def stage_options(func):
    """``--force`` and ``--dry-run`` for a stage command."""
    func = click.option("--dry-run", is_flag=True, help="Print what would run and why; change nothing.")(func)
    func = click.option("--force", is_flag=True, help="Recompute this stage even if its output is cached.")(func)
    return func


@click.group(context_settings={"help_option_names": ["-h", "--help"], "max_content_width": 100})
@click.option("--config", "config_path", metavar="FILE", help="YAML config file or built-in name (default: the paper's setup).")
@click.option("--set", "overrides", multiple=True, metavar="KEY=VALUE", help="Override a config field, e.g. --set train.lr=1e-4.")
@click.option("--workdir", default=DEFAULT_WORKDIR, show_default=True, metavar="DIR", help="Where stage outputs are cached.")
@click.option("-v", "--verbose", is_flag=True, help="Debug logging and tracebacks on errors.")
@click.option("-q", "--quiet", is_flag=True, help="No progress bars and fewer messages (for CI logs).")
@click.version_option(package_name="calibpipe")
@click.pass_context
def cli(ctx: click.Context, config_path: str | None, overrides: tuple[str, ...], workdir: str, verbose: bool, quiet: bool) -> None:
    """Targetless LiDAR-camera calibration for low-resolution LiDAR: dataset prep, training, batch calibration."""
    global _verbose
    _verbose = verbose
    set_quiet(quiet)
    logging.basicConfig(
        level=logging.DEBUG if verbose else (logging.WARNING if quiet else logging.INFO),
        format="%(message)s",
        stream=sys.stderr,
        force=True,
    )
    ctx.obj = Session(config_path, overrides, workdir)


@cli.command()
@click.option("--keys", is_flag=True, help="Print each stage's cache key instead (e.g. for a CI cache key).")
@click.pass_obj
def status(session: Session, keys: bool) -> None:
    """One line per stage: cached, missing, or stale (and which config keys changed)."""
    pipeline = session.pipeline()
    if keys:
        for name in pipeline.specs:
            click.echo(f"{name} {pipeline.key(name)}")
        return
    rows = pipeline.status()
    if not rows:
        click.echo("no stages are defined yet")
    width = max((len(name) for name, _, _ in rows), default=0)
    for name, state, where in rows:
        click.echo(f"{name:<{width}}  {state}" + (f"  {where}" if where else ""))


@cli.command("check-regression")
@click.argument("thresholds", type=click.Path(dir_okay=False))
@click.pass_obj
def check_regression(session: Session, thresholds: str) -> None:
    """Fail (exit 1) when cached metrics cross the limits in THRESHOLDS (see configs/regression.yaml)."""
    from pipeline.workflow.regression import check_thresholds, load_checks

    checks = load_checks(Path(thresholds))
    failures = check_thresholds(session.pipeline(), checks)
    for line in failures:
        click.echo(f"regression: {line}", err=True)
    if failures:
        raise StageError(f"{len(failures)} of {len(checks)} metric checks failed")
    click.echo(f"{len(checks)} metric checks passed")


@cli.group("config")
def config_group() -> None:
    """Inspect the configuration."""


@config_group.command("show")
@click.pass_obj
def config_show(session: Session) -> None:
    """Print the resolved config (file + --set overrides + defaults) as YAML."""
    click.echo(config_module.dump_yaml(session.config), nl=False)


@cli.command()
@stage_options
@click.pass_obj
def demo(session: Session, force: bool, dry_run: bool) -> None:
    """Run the whole pipeline end to end (use with --config tiny for the CPU demo)."""
    pipeline = session.pipeline()
    targets = list(pipeline.specs)
    if not targets:
        click.echo("no stages are defined yet")
        return
    outputs = pipeline.run(targets, force=targets if force else (), dry_run=dry_run)
    for name, path in outputs.items():
        click.echo(f"{name}: {path}")
    if "evaluate" in outputs:
        click.echo("")
        click.echo((outputs["evaluate"] / "table.md").read_text(), nl=False)
    if "calibrate" in outputs:
        reports = outputs["calibrate"] / "reports"
        click.echo("")
        for report in sorted(reports.glob("*/report.json")):
            overlays = ", ".join(p.name for p in sorted(report.parent.glob("*.png")))
            click.echo(f"report: {report} (overlays beside it: {overlays})")
        click.echo(f"summary: {reports / 'summary.json'}; errors against the synthetic truth: "
                   f"{outputs['calibrate'] / 'truth.json'}")


def _register_stage_commands() -> None:
    from stages import stage_modules

    for module in stage_modules():
        if hasattr(module, "register"):
            module.register(cli)


_register_stage_commands()


def main(argv: list[str] | None = None) -> None:
    """Console entry point: maps errors to one line and an exit code."""
    try:
        cli.main(args=argv, prog_name="calibpipe", standalone_mode=False)
    except click.exceptions.Exit as exc:
        sys.exit(exc.exit_code)
    except click.ClickException as exc:
        click.echo(f"error: {exc.format_message()}", err=True)
        sys.exit(exc.exit_code)
    except click.exceptions.Abort:
        click.echo("error: aborted", err=True)
        sys.exit(130)
    except CalibpipeError as exc:
        if _verbose:
            traceback.print_exc()
        click.echo(f"error: {exc}", err=True)
        sys.exit(exc.exit_code)
    except KeyboardInterrupt:
        click.echo("error: interrupted", err=True)
        sys.exit(130)
    except Exception as exc:  # a bug: say so in one line, the traceback with -v
        if _verbose:
            traceback.print_exc()
        click.echo(f"error: internal error: {type(exc).__name__}: {exc} (rerun with -v for the traceback)", err=True)
        sys.exit(1)
