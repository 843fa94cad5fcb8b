"""Where numba keeps the compiled kernels: a per-user cache directory, never the package.

numba's default cache (``cache=True``) writes ``__pycache__/<module>.<kernel>-<line>.nbi``
and ``.nbc`` files next to the kernels' modules. In an installed package that is
site-packages, which may be read-only, is shared by users, and keeps the folders after
``pip uninstall`` (pip removes the files it installed only), where Python then finds
``structure_node`` and ``fluid_node`` as empty namespace packages. So every process that
compiles or loads kernels (the coordinator in process, the nodes) points numba at

    ``$NUMBA_CACHE_DIR``, if the user set it; else
    ``$XDG_CACHE_HOME/inflatables/numba``, ``~/.cache/inflatables/numba`` without it;
    ``<tmp>/inflatables-numba-<uid>`` if that directory cannot be created,

through ``NUMBA_CACHE_DIR`` (:func:`use_user_cache`, called by the kernels packages before
any module of theirs imports numba). numba keeps one subfolder per source directory
(``<folder name>_<sha1 of its absolute path>``, :func:`kernel_cache_folder`), so an
installed copy and a source tree have caches of their own; a kernel whose source file
changed (size or time stamp) is compiled again.
"""

from __future__ import annotations

import hashlib
import os
import sys
import tempfile
from pathlib import Path

__all__ = ["CACHE_VARIABLE", "cache_directory", "kernel_cache_folder", "use_user_cache"]

CACHE_VARIABLE = "NUMBA_CACHE_DIR"
"""numba's environment variable of its cache directory."""


def cache_directory() -> Path:
    """The cache directory of the compiled kernels (module docstring), created if missing."""
    given = os.environ.get(CACHE_VARIABLE)
    if given:
        return Path(given)
    base = os.environ.get("XDG_CACHE_HOME") or os.path.join(os.path.expanduser("~"), ".cache")
    path = Path(base) / "inflatables" / "numba"
    try:
        path.mkdir(parents=True, exist_ok=True)
    except OSError:  # no writable home (a service account): a per-user temporary folder
        path = Path(tempfile.gettempdir()) / f"inflatables-numba-{os.getuid()}"
        path.mkdir(mode=0o700, exist_ok=True)
    return path


def kernel_cache_folder(source: str | os.PathLike) -> Path:
    """The folder where numba keeps the kernels of the module file ``source``: numba's
    ``UserProvidedCacheLocator`` names it ``<parent folder>_<sha1 hex of the parent's
    absolute path>`` inside :func:`cache_directory`."""
    parent = os.path.dirname(os.path.abspath(source))
    digest = hashlib.sha1(parent.encode()).hexdigest()
    return cache_directory() / f"{os.path.basename(parent)}_{digest}"


def use_user_cache() -> Path:
    """Set ``NUMBA_CACHE_DIR`` to :func:`cache_directory` for this process and the
    processes it starts; if numba's configuration is already loaded (numba imported
    before), reload it so that the kernels compiled from now on use it. Returns the
    directory."""
    path = cache_directory()
    if os.environ.get(CACHE_VARIABLE) != str(path):
        os.environ[CACHE_VARIABLE] = str(path)
        config = sys.modules.get("numba.core.config")
        if config is not None:
            config.reload_config()
    return path
