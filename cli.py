"""The ``vnla`` command: options, progress and errors only; all work is done by ``vnla_tools``."""

from __future__ import annotations

import sys
from pathlib import Path
from typing import Any, Callable

import click

from vnla_tools import __version__
from vnla_tools.errors import DataError
from vnla_tools.io.dataroot import DataRoot, resolve_data_root


def data_option(func: Callable[..., Any]) -> Callable[..., Any]:
    """``--data DIR``: the data root (else $VNLA_DATA_DIR, $PT_DATA_DIR, ./data, embedded default)."""
    return click.option(
        "--data",
        "data",
        type=click.Path(file_okay=False, path_type=Path),
        default=None,
        help="Data root (default: $VNLA_DATA_DIR, $PT_DATA_DIR, ./data, else the embedded default world).",
    )(func)


def root_of(data: Path | None) -> DataRoot:
    """Resolve the data root the way every subcommand does."""
    return resolve_data_root(data)


@click.group(context_settings={"help_option_names": ["-h", "--help"], "max_content_width": 100})
@click.version_option(__version__, prog_name="vnla")
def vnla() -> None:
    """Vision-based navigation with language-based assistance: simulator, datasets, COM, agent, reports.

    Pipeline: make-world | real data -> build-com, gen-tasks -> gen-mp -> train -> evaluate -> report.
    `vnla demo` runs all of it on the embedded default world.
    """


# --- commands (each: parse options, call one library function, print a summary) ---


# --- end of commands ---


def main() -> None:
    """Console entry point: bad input becomes a one-line error and exit status 1, never a traceback."""
    try:
        vnla.main(standalone_mode=False)
    except DataError as exc:
        click.echo(f"vnla: error: {exc}", err=True)
        sys.exit(1)
    except click.exceptions.Abort:
        click.echo("vnla: aborted", err=True)
        sys.exit(130)
    except click.ClickException as exc:
        exc.show()
        sys.exit(exc.exit_code)
    except click.exceptions.Exit as exc:
        sys.exit(exc.exit_code)


if __name__ == "__main__":
    main()
