"""Registers ``uav_tl/RadioMap-v0`` with gymnasium in every interpreter of an environment where
uav-tl is installed, so that ``gymnasium.make("uav_tl/RadioMap-v0")`` works without a prior
``import uav_tl.env``: in the workers of subprocess vector envs (SB3's ``SubprocVecEnv``,
gymnasium's ``AsyncVectorEnv``), which are fresh interpreters that know only the id.

gymnasium 1.x has no plugin entry points, so the package installs a one-line ``.pth`` file,
``uav_tl-gymnasium.pth`` (written by ``setup.py`` into wheels and editable installs), which
imports this module when the interpreter starts. It imports nothing (``sys`` only) and puts a
finder at the front of ``sys.meta_path`` that waits for ``gymnasium``: right after gymnasium is
first imported, it registers the id with a string entry point, so uav_tl (and torch) load only
when the env is made. Until then the finder costs one string comparison per import; interpreters
that never import gymnasium pay nothing else, and ``python -S`` (no site) skips all of it.

This module is not part of the ``uav_tl`` package on purpose: importing anything of it at
interpreter start would cost every Python process of the environment. The values below are the
package's own (``uav_tl.env.registration``); ``tests/test_gym.py`` checks that they agree.
"""

import sys

ENV_ID = "uav_tl/RadioMap-v0"
ENTRY_POINT = "uav_tl.env.gym_env:RadioMapGymEnv"
MAX_EPISODE_STEPS = 100  # uav_tl.env.WorldConfig().max_steps


def register(gymnasium) -> None:
    """Registers the id with ``gymnasium`` (the module) unless it is there already."""
    if ENV_ID not in gymnasium.registry:
        gymnasium.register(id=ENV_ID, entry_point=ENTRY_POINT, max_episode_steps=MAX_EPISODE_STEPS)


class _RegisteringLoader:
    """gymnasium's own loader, which registers the id once the module has run."""

    def __init__(self, loader):
        self._loader = loader

    def __getattr__(self, name):  # get_code, get_resource_reader, is_package, ...: the real loader's
        return getattr(self._loader, name)

    def create_module(self, spec):
        return self._loader.create_module(spec)

    def exec_module(self, module):
        self._loader.exec_module(module)
        # gymnasium is imported: put its own loader back and stand down
        module.__loader__ = self._loader
        if getattr(module, "__spec__", None) is not None:
            module.__spec__.loader = self._loader
        _uninstall()
        try:
            register(module)
        except Exception as err:  # never break `import gymnasium` for the whole environment
            import warnings

            warnings.warn(f"uav-tl: could not register {ENV_ID} with gymnasium: {err!r}", stacklevel=2)


class _GymnasiumFinder:
    """A meta path finder that finds nothing itself: it wraps the loader of ``gymnasium``'s spec."""

    def find_spec(self, name, path=None, target=None):
        if name != "gymnasium":
            return None
        for finder in sys.meta_path:
            if finder is self or not hasattr(finder, "find_spec"):
                continue
            spec = finder.find_spec(name, path, target)
            if spec is not None:
                if spec.loader is not None and not isinstance(spec.loader, _RegisteringLoader):
                    spec.loader = _RegisteringLoader(spec.loader)
                return spec
        return None  # no gymnasium here: the import fails as it would have

    def invalidate_caches(self):
        pass


_FINDER = _GymnasiumFinder()


def _uninstall() -> None:
    if _FINDER in sys.meta_path:
        sys.meta_path.remove(_FINDER)


def install() -> None:
    """Registers now if gymnasium is imported already, else when it is (called by the ``.pth``)."""
    gymnasium = sys.modules.get("gymnasium")
    if gymnasium is not None and hasattr(gymnasium, "registry"):
        register(gymnasium)
    elif _FINDER not in sys.meta_path:
        sys.meta_path.insert(0, _FINDER)
