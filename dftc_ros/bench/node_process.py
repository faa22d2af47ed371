"""A dftc_ros node executable started by a benchmark, in its own process group."""

import os
from pathlib import Path
import signal
import subprocess
import sys
import time
from typing import Dict, Mapping, Optional

from dftc_ros.core.errors import DftcError
import yaml


class NodeProcess:
    """Run ``python -m module --ros-args -p name:=value ...`` with its output in ``log_path``.

    The child runs the same dftc_ros as this process (a source tree or an install).
    extra_env: variables added to the child's environment (e.g. ROS_DOMAIN_ID).
    """

    def __init__(self, module: str, parameters: Dict, log_path: Path,
                 extra_env: Optional[Mapping[str, str]] = None):
        arguments = ['--ros-args']
        for name, value in parameters.items():
            text = yaml.safe_dump(value, default_flow_style=True).strip()
            if text.endswith('...'):
                text = text[:-3].strip()
            arguments += ['-p', f'{name}:={text}']
        import dftc_ros

        root = str(Path(dftc_ros.__file__).resolve().parents[1])
        path = [root] + [p for p in os.environ.get('PYTHONPATH', '').split(os.pathsep) if p]
        env = dict(os.environ, PYTHONUNBUFFERED='1', RCUTILS_LOGGING_BUFFERED_STREAM='0',
                   PYTHONPATH=os.pathsep.join(path), **dict(extra_env or {}))
        self.log_path = Path(log_path)
        self._log = open(self.log_path, 'wb')
        self.process = subprocess.Popen([sys.executable, '-m', module] + arguments,
                                        stdin=subprocess.DEVNULL, stdout=self._log,
                                        stderr=subprocess.STDOUT, env=env,
                                        start_new_session=True)

    def log(self) -> str:
        """Return everything the process printed so far."""
        self._log.flush()
        return self.log_path.read_text(errors='replace')

    def wait_ready(self, timeout_s: float) -> None:
        """Wait for the node's ``ready:`` log line; raise if it exits or times out."""
        deadline = time.monotonic() + timeout_s
        while 'ready:' not in self.log():
            if self.process.poll() is not None or time.monotonic() > deadline:
                raise DftcError(f'{self.log_path.stem} did not become ready:\n{self.log()}')
            time.sleep(0.1)

    def rss_mb(self) -> float:
        """Return the process's resident memory, MiB (0 once it ended)."""
        try:
            text = Path(f'/proc/{self.process.pid}/status').read_text()
        except OSError:
            return 0.0
        for line in text.splitlines():
            if line.startswith('VmRSS:'):
                return int(line.split()[1]) / 1024.0
        return 0.0

    def stop(self) -> Optional[int]:
        """Stop it (SIGINT, then SIGKILL) and return its exit status."""
        for sig in (signal.SIGINT, signal.SIGKILL):
            if self.process.poll() is not None:
                break
            try:
                os.killpg(self.process.pid, sig)
                self.process.wait(timeout=15.0)
            except (ProcessLookupError, subprocess.TimeoutExpired):
                pass
        self._log.close()
        return self.process.poll()
