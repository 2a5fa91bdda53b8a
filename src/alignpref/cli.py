"""The ``alignpref`` command line: experiments (run, plot, summarize) and labeling (label, serve)."""

from __future__ import annotations

import click

from alignpref import __version__
from alignpref.interfaces.cli import label, serve


@click.group(context_settings={"help_option_names": ["-h", "--help"]})
@click.version_option(__version__, prog_name="alignpref")
def main() -> None:
    """Active preference-based reward learning that targets the alignment you care about."""


main.add_command(label)
main.add_command(serve)
