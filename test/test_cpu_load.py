"""The bounded CPU burners of benchmarks and `fusion-poser demo --load`."""

import os
import time

import pytest

from fusion_poser_ros.cpu_load import CpuLoad


def _cpu_s(pid: int) -> float:
    with open(f"/proc/{pid}/stat", encoding="ascii") as f:
        fields = f.read().rsplit(")", 1)[1].split()
    return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")   # utime + stime


def test_burners_burn_and_stop_with_the_block_or_by_themselves():
    with CpuLoad(1) as load:
        (p,) = load._procs                                    # noqa: SLF001
        time.sleep(1.0)                                     # started (spawn)
        before = _cpu_s(p.pid)
        time.sleep(1.0)
        assert p.is_alive() and _cpu_s(p.pid) - before > 0.1   # busy, not sleeping
    assert not p.is_alive()
    with CpuLoad(1, max_s=0.3) as load:
        (p,) = load._procs                                    # noqa: SLF001
        p.join(timeout=10.0)
        assert not p.is_alive()                             # bounded even if never told
    with pytest.raises(ValueError, match="load"):
        CpuLoad(-1)
