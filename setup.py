"""Ships the repository's top-level ``conf/`` inside the package (as ``uav_tl/conf``), so a wheel
install finds its Hydra configs from any folder, and installs ``uav_tl-gymnasium.pth`` into
site-packages (wheels and editable installs alike), whose one line registers the gymnasium id
``uav_tl/RadioMap-v0`` in every interpreter once gymnasium is imported (``_uav_tl_gymnasium.py``,
a top-level module that imports nothing at interpreter start). Everything else is in
``pyproject.toml``."""

import shutil
from pathlib import Path

from setuptools import setup
from setuptools.command.build_py import build_py

ROOT = Path(__file__).resolve().parent
CONF = ROOT / "conf"
GYM_HOOK = "_uav_tl_gymnasium"  # the module the .pth imports (a py_module, beside the package)
# .pth files run in name order: this one sorts after setuptools' "__editable__.*" finder, which
# makes an editable install's modules importable
GYM_PTH = "uav_tl-gymnasium.pth"


# site runs a .pth line that starts with "import"; a missing module (a deleted checkout under an
# editable install) must not print a traceback at every interpreter start, hence the try
GYM_PTH_TEXT = (
    f"# uav-tl: registers the gymnasium id uav_tl/RadioMap-v0 once gymnasium is imported ({GYM_HOOK}.py)\n"
    f'import sys; exec("try:\\n import {GYM_HOOK}\\nexcept ImportError:\\n pass\\nelse:\\n {GYM_HOOK}.install()")\n'
)


def write_gym_pth(folder) -> Path:
    path = Path(folder) / GYM_PTH
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(GYM_PTH_TEXT)
    return path


class BuildPy(build_py):
    def run(self):
        super().run()
        if getattr(self, "editable_mode", False):
            # an editable install reads conf/ where it is (uav_tl.CONF_DIR); its wheel is made of what
            # `install` puts in its folder (setuptools' editable_wheel points install_lib there), not of
            # build_lib, so the .pth goes there
            write_gym_pth(self.get_finalized_command("install").install_lib)
            return
        write_gym_pth(self.build_lib)
        target = Path(self.build_lib) / "uav_tl" / "conf"
        shutil.rmtree(target, ignore_errors=True)
        shutil.copytree(CONF, target, ignore=shutil.ignore_patterns("__pycache__", "*.pyc"))


setup(py_modules=[GYM_HOOK], cmdclass={"build_py": BuildPy})
