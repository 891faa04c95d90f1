"""The ``calibpipe`` group: ``calibpipe [--config FILE] [--set K=V]... [--workdir DIR] [-v] [-q] COMMAND``.

User errors print one line ``error: ...`` and exit with 2 (usage and configuration) or 1 (runtime failures);
a traceback is printed only with ``-v``. Stage commands share :func:`stage_options`: ``--force`` (recompute this
stage) and ``--dry-run`` (say what would run and why, change nothing); missing upstream stages run first.
Nothing heavy is imported until a command runs, so ``calibpipe --help`` loads no torch.
"""

from __future__ import annotations

import logging
import sys
import traceback
from pathlib import Path
from typing import TYPE_CHECKING

import click

from pipeline.cli.importing import import_group
from pipeline.core.progress import set_quiet
from pipeline.errors import CalibpipeError

if TYPE_CHECKING:
    from pipeline.config import Config, ConfigSources
    from pipeline.workflow.runner import Pipeline

DEFAULT_WORKDIR = "calibpipe-work"
_verbose = False


class Session:
    """What the group options resolve to; built lazily so ``--help`` never loads anything."""

    def __init__(self, config_path: str | None, overrides: tuple[str, ...], workdir: str) -> None:
        from pipeline.config import find_config

        self.config_path = find_config(config_path) if config_path else None
        self.overrides = overrides
        self.workdir = Path(workdir)
        self._resolved: tuple[Config, ConfigSources] | None = None

    def resolved(self) -> tuple[Config, ConfigSources]:
        """The config and what it was built from (files, bases, ``--set``)."""
        if self._resolved is None:
            from pipeline.config import resolve_config

            self._resolved = resolve_config(self.config_path, self.overrides)
        return self._resolved

    @property
    def config(self) -> Config:
        return self.resolved()[0]

    def pipeline(self) -> Pipeline:
        from pipeline.workflow.runner import Pipeline
        from stages import build_specs

        return Pipeline(self.config, self.workdir, build_specs(self.config))

    def run(self, targets: list[str], force: bool, dry_run: bool) -> dict[str, Path]:
        return self.pipeline().run(targets, force=targets if force else (), dry_run=dry_run)


def stage_options(func):
    """``--force`` and ``--dry-run`` for a stage command."""
    func = click.option("--dry-run", is_flag=True, help="Print what would run and why; change nothing.")(func)
    func = click.option("--force", is_flag=True, help="Recompute this stage even if its output is cached.")(func)
    return func


def check_ranges(session: Session, names: tuple[str, ...]) -> list[str]:
    """The config's range names; a usage error naming the first of ``names`` that is not one of them."""
    ranges = [s.name for s in session.config.stages]
    unknown = [n for n in names if n not in ranges]
    if unknown:
        raise click.UsageError(f"--stage {unknown[0]}: not a range of this config ({', '.join(ranges)})")
    return ranges


@click.group(context_settings={"help_option_names": ["-h", "--help"], "max_content_width": 100})
@click.option(
    "--config", "config_path", metavar="FILE", help="YAML config file or built-in name (default: the paper's setup)."
)
@click.option(
    "--set", "overrides", multiple=True, metavar="KEY=VALUE", help="Override a config field, e.g. --set train.lr=1e-4."
)
@click.option(
    "--workdir", default=DEFAULT_WORKDIR, show_default=True, metavar="DIR", help="Where stage outputs are cached."
)
@click.option("-v", "--verbose", is_flag=True, help="Debug logging and tracebacks on errors.")
@click.option("-q", "--quiet", is_flag=True, help="No progress bars and fewer messages (for CI logs).")
@click.version_option(package_name="calibpipe")
@click.pass_context
def cli(
    ctx: click.Context, config_path: str | None, overrides: tuple[str, ...], workdir: str, verbose: bool, quiet: bool
) -> None:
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


cli.add_command(import_group)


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
