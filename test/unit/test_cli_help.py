"""Every verb of ``rov-depth`` answers ``--help`` (the registry ``cli.COMMANDS`` walked)."""

from pathlib import Path
import subprocess
import sys

import pytest

from rov_depth_control import cli

ROV_DEPTH = Path(sys.executable).with_name('rov-depth')


def _help(capsys, argv):
    with pytest.raises(SystemExit) as exit_info:
        cli.main(argv)
    out = capsys.readouterr()
    return exit_info.value.code, out.out, out.err


def test_top_level_help_lists_every_verb(capsys):
    code, out, err = _help(capsys, ['--help'])
    assert code == 0, err
    assert out.startswith('usage: rov-depth ')
    for verb, (_module, help_text) in cli.COMMANDS.items():
        assert verb in out
        # The one-line help as written (argparse may wrap it): its words in order.
        assert ' '.join(help_text.split()) in ' '.join(out.split()), verb


@pytest.mark.parametrize('verb', list(cli.COMMANDS))
def test_each_verb_help(capsys, verb):
    code, out, err = _help(capsys, [verb, '--help'])
    assert code == 0, err
    assert out.startswith(f'usage: rov-depth {verb} ')
    description = cli.COMMANDS[verb][1]
    assert ' '.join(description.split()) in ' '.join(out.split())
    assert '%(' not in out and '%%' not in out  # no unformatted argparse placeholders
    assert '-h, --help' in out


def test_installed_command_help():
    r = subprocess.run([str(ROV_DEPTH), '--help'], capture_output=True, text=True, timeout=60)
    assert r.returncode == 0, r.stderr
    assert r.stdout.startswith('usage: rov-depth ') and 'compare' in r.stdout
    assert r.stderr == ''
