"""glibc's malloc arenas, capped for the services off the real-time path (motionmesh.memory)."""

import subprocess
import sys
import textwrap

import pytest

_PROBE = textwrap.dedent("""
    import ctypes, sys, tempfile, threading
    import numpy  # its threads start at import, as in a service
    from motionmesh.memory import limit_malloc_arenas
    if sys.argv[1] == "capped":
        assert limit_malloc_arenas(2)
    barrier = threading.Barrier(8)
    def work():  # eight threads allocating at once: each would get an arena of its own
        barrier.wait()
        for _ in range(100):
            blocks = [bytearray(200_000) for _ in range(20)]
            del blocks
    threads = [threading.Thread(target=work) for _ in range(8)]
    [t.start() for t in threads]
    [t.join() for t in threads]
    libc = ctypes.CDLL(None)
    libc.fopen.restype = ctypes.c_void_p
    path = tempfile.mktemp()
    f = libc.fopen(path.encode(), b"w")
    libc.malloc_info(0, ctypes.c_void_p(f))
    libc.fclose(ctypes.c_void_p(f))
    print(open(path).read().count("<heap nr="))
""")


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="glibc's mallopt")
def test_a_capped_process_keeps_two_malloc_arenas_however_many_threads_allocate():
    def arenas(mode: str) -> int:
        return int(subprocess.run([sys.executable, "-c", _PROBE, mode], capture_output=True, text=True,
                                  check=True).stdout)

    assert arenas("capped") <= 2 < arenas("default")
