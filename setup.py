"""Build hook: bundle acados' AVX2 HPIPM/BLASFEO into the wheel (hil_runtime/nmpc/blas_bundle.py says why).

Everything else about the package is declared in pyproject.toml.
"""
import importlib.util
from pathlib import Path

from setuptools import setup
from setuptools.command.build_py import build_py
from setuptools.dist import Distribution

_spec = importlib.util.spec_from_file_location("blas_bundle", Path(__file__).parent / "hil_runtime/nmpc/blas_bundle.py")
blas_bundle = importlib.util.module_from_spec(_spec)
_spec.loader.exec_module(blas_bundle)


class BuildPyWithBlas(build_py):
    def run(self):
        super().run()
        if not self.editable_mode:
            print(blas_bundle.bundle_into(Path(self.build_lib)))


class PlatformDistribution(Distribution):
    def has_ext_modules(self):          # the bundle holds shared libraries: a platform wheel, not py3-none-any
        return blas_bundle.acados_install_dir() is not None


setup(cmdclass={"build_py": BuildPyWithBlas}, distclass=PlatformDistribution)
