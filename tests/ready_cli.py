"""The signal tests' handshake: the CLI in a child that prints READY on stdout once a loop's
signal guard is in force (a signal sent before that would hit the default handler and race
the guard). The child imports this checkout (PYTHONPATH), not an installed copy."""
import os
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
ENV = dict(os.environ, PYTHONPATH=str(ROOT) + os.pathsep + os.environ.get("PYTHONPATH", ""))

READY_CLI = (
    "import sys\n"
    "from comet_sim import cli; from comet_sim.base import signals\n"
    "_enter = signals.Guard.__enter__\n"
    "def _ready(self):\n"
    "    g = _enter(self)\n"
    "    if not self.defer:\n"
    "        sys.__stdout__.write('READY\\n'); sys.__stdout__.flush()\n"
    "    return g\n"
    "signals.Guard.__enter__ = _ready\n"
    "sys.exit(cli.main(sys.argv[1:]))\n"
)


def spawn_ready(argv, cwd) -> subprocess.Popen:
    """Start ``comet-sim argv`` in ``cwd`` and return once its signal guard is installed."""
    p = subprocess.Popen([sys.executable, "-c", READY_CLI, *argv], cwd=cwd, env=ENV,
                         stdin=subprocess.DEVNULL, stdout=subprocess.PIPE, stderr=subprocess.PIPE)
    line = p.stdout.readline()
    assert line.strip() == b"READY", (line, p.stderr.read().decode(errors="replace") if p.poll() is not None else "")
    return p
