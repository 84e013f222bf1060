"""A long-running service's resident memory: glibc's malloc arenas.

glibc gives each thread that allocates while another holds the main arena an arena of its own,
up to 8 per core; each keeps the pages its thread freed. Zenoh's runtime threads, numpy and
rerun's sink threads all allocate, so a service's memory grew with whichever arena last took a
burst. Over the same 3.5 minutes of two box loops (35 s to 240 s, default arenas, then two for
every service): the learning service grew 2.2 MB, then 0.5 MB; the recorder 2.4 MB, then 0.7 MB
(and started 12 MB smaller); the bridge and the controller about 2 MB either way.

The real-time services (the controller, the bridge) keep glibc's default: fewer arenas would
make their tick threads share malloc's locks with Zenoh's threads.
"""

from __future__ import annotations

import sys

#: Arenas a service that is not on the real-time path keeps (the main one and one for its threads).
SERVICE_MALLOC_ARENAS = 2
_M_ARENA_MAX = -8  # mallopt's parameter (glibc's malloc.h)


def limit_malloc_arenas(arenas: int = SERVICE_MALLOC_ARENAS) -> bool:
    """Cap the number of glibc malloc arenas of this process at ``arenas`` (arenas made later
    than the cap reach it are not made; the ones already there stay). True if glibc took it;
    False elsewhere (musl, macOS), which changes nothing but the memory figures. Call it early:
    before the threads that allocate start."""
    if not sys.platform.startswith("linux"):
        return False
    import ctypes

    try:
        libc = ctypes.CDLL(None)
        return bool(libc.mallopt(ctypes.c_int(_M_ARENA_MAX), ctypes.c_int(int(arenas))))
    except (OSError, AttributeError):  # no glibc mallopt
        return False
