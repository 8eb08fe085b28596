"""The ``revealnet`` command: subcommands listed without importing them, options per command."""

import subprocess
import sys

import pytest

from revealnet_ros.cli import build_parser, main, SUBCOMMANDS

CHECK = r"""
import sys
from revealnet_ros.cli import main
try:
    main(['--help'])
except SystemExit:
    pass
print('torch' in sys.modules)
"""


def test_top_level_help_imports_no_subcommand():
    result = subprocess.run(
        [sys.executable, '-c', CHECK], capture_output=True, text=True, timeout=120
    )
    assert result.returncode == 0, result.stderr
    lines = result.stdout.strip().splitlines()
    assert lines[-1] == 'False'
    assert all(name in result.stdout for name in SUBCOMMANDS)


def test_only_the_chosen_command_gets_its_options(capsys):
    parser = build_parser(['show'])
    args = parser.parse_args(['show', 'scene.npz', '--out', 'x.png'])
    assert args.command == 'show' and args.out == 'x.png'
    assert main([]) == 2  # no command: the help, exit status 2
    assert 'COMMAND' in capsys.readouterr().out
    with pytest.raises(SystemExit):
        main(['replay', '--augmentations', '3', 'bag', '--out', 'o'])
    assert 'invalid choice' in capsys.readouterr().err
