"""A client of ducklane's pipe protocol v1 (`ducklane run --world pipe`, README "Pipe bridge").

Frame (simulator -> ducklane): b"DLF1", u32 seq, u64 t_ns, u16 width, u16 height, fourcc
b"RGB3", u32 payload_len, payload (RGB rows, top first). Command (ducklane -> simulator):
b"DLC1", u32 seq, u64 t_ns, f32 left, f32 right. All little-endian, one command per frame,
lockstep. ducklane logs to stderr, which goes to a file here so the pipe never blocks on it.
Closing stdin ends the process (exit 0, with its report on stderr and in --report FILE).
"""

import json
import os
import struct
import subprocess
import tempfile

import numpy as np

FRAME = struct.Struct("<4sIQHH4sI")
COMMAND = struct.Struct("<4sIQff")


class DucklaneError(RuntimeError):
    pass


class DucklanePipe:
    def __init__(self, binary, config=None, log_path=None, report_path=None, record=None):
        """`record`: (log path, keep every Nth frame's pixels) for ducklane's `--record`."""
        self.binary = binary
        self.cmd = [binary, "run", "--world", "pipe"]
        if config:
            self.cmd += ["--config", str(config)]
        if record:
            self.cmd += ["--record", str(record[0]), "--record-every", str(record[1])]
        self._tmp = None
        if log_path is None or report_path is None:
            self._tmp = tempfile.TemporaryDirectory(prefix="ducklane-gym-")
        self.log_path = log_path or os.path.join(self._tmp.name, "ducklane.log")
        self.report_path = report_path or os.path.join(self._tmp.name, "report.json")
        self.cmd += ["--report", str(self.report_path)]
        self._log = open(self.log_path, "wb")
        try:
            self.proc = subprocess.Popen(self.cmd, stdin=subprocess.PIPE, stdout=subprocess.PIPE,
                                         stderr=self._log, bufsize=0)
        except OSError as e:
            self._log.close()
            raise DucklaneError(f"cannot start {binary}: {e}") from e
        self.returncode = None

    def command(self, seq, t_ns, rgb):
        """Send one RGB frame (HxWx3 uint8), return ducklane's (left, right) duties."""
        h, w, _ = rgb.shape
        payload = np.ascontiguousarray(rgb, dtype=np.uint8).tobytes()
        try:
            self.proc.stdin.write(FRAME.pack(b"DLF1", seq, int(t_ns), w, h, b"RGB3", len(payload)))
            self.proc.stdin.write(payload)
            answer = _read_exact(self.proc.stdout, COMMAND.size)
        except (BrokenPipeError, OSError):
            answer = b""
        if len(answer) < COMMAND.size:
            code = self.proc.wait(timeout=10)
            raise DucklaneError(f"ducklane stopped answering at frame {seq} (exit code {code}); "
                                f"its log:\n{self.log_tail()}")
        magic, aseq, _t, left, right = COMMAND.unpack(answer)
        if magic != b"DLC1" or aseq != seq:
            raise DucklaneError(f"unexpected answer to frame {seq}: {magic!r} seq {aseq}")
        return float(left), float(right)

    def close(self, timeout=30):
        """Close stdin and wait; returns the exit code."""
        if self.returncode is None:
            try:
                self.proc.stdin.close()
            except OSError:
                pass
            try:
                self.returncode = self.proc.wait(timeout=timeout)
            except subprocess.TimeoutExpired:
                self.proc.kill()
                self.returncode = self.proc.wait()
            self._log.close()
        return self.returncode

    def report(self):
        """ducklane's JSON run report (None if it wrote none)."""
        try:
            with open(self.report_path) as f:
                return json.load(f)
        except (OSError, ValueError):
            return None

    def log_tail(self, lines=20):
        try:
            with open(self.log_path, "rb") as f:
                text = f.read().decode(errors="replace")
        except OSError:
            return ""
        return "\n".join(text.splitlines()[-lines:])

    def cleanup(self):
        if self._tmp is not None:
            self._tmp.cleanup()


def _read_exact(stream, n):
    buf = b""
    while len(buf) < n:
        chunk = stream.read(n - len(buf))
        if not chunk:
            break
        buf += chunk
    return buf
