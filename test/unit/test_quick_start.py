"""The README's quick start: its first command prints Table 1 to stdout in seconds."""

from pathlib import Path
import re
import shlex
import subprocess
import sys

ROOT = Path(__file__).resolve().parents[2]
ROV_DEPTH = Path(sys.executable).with_name('rov-depth')


def quick_start_commands():
    """Return the command lines of the README's Quick start block (comments left out)."""
    section = ROOT.joinpath('README.md').read_text().split('## Quick start', 1)[1]
    block = re.search(r'```bash\n(.*?)```', section, re.S).group(1)
    return [line for line in block.splitlines() if line.strip() and not line.startswith('#')]


def test_first_command_shows_table1(tmp_path):
    first = quick_start_commands()[0]
    setup, _, run = first.partition(' && ')
    assert setup == 'bash scripts/bootstrap.sh'  # the venv every later line uses
    argv = shlex.split(run)
    assert argv[:2] == ['.venv/bin/rov-depth', 'simulate'], first
    out_at = argv.index('--out') + 1
    argv[out_at] = str(tmp_path / 'simulate')  # the same command, another --out
    r = subprocess.run([str(ROV_DEPTH), *argv[1:]], capture_output=True, text=True,
                       timeout=120, cwd=ROOT)
    assert r.returncode == 0, r.stderr
    assert r.stdout.startswith('Table 1 (mean squares)') and r.stdout.endswith('\n')
    for column in ('Conventional FL', "Rosenblatt's perceptron", 'RBF - delta rule',
                   'RBF - pseudoinverse'):
        assert column in r.stdout
    rows = [line for line in r.stdout.splitlines() if line.startswith(('| Control', '| Position'))]
    assert len(rows) == 2 and all(row.count('(paper ') == 4 for row in rows)
    assert (tmp_path / 'simulate' / 'table1.md').is_file()


def test_then_main_job_then_tests():
    assert quick_start_commands()[1:] == ['bash scripts/main.sh', 'bash scripts/test.sh']
