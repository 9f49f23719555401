"""The subcommands' options (``HELP`` and ``add_arguments(parser)``), one module per
command: argparse and numpy-free constants only, so that ``planecal COMMAND --help`` and a
usage error import no numpy, scipy or pipeline. The run of each command is its module
``planecal.cli.<command>``, imported when the command runs."""
