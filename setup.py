"""Build the compiled kernels of the hierarchy (everything else is in pyproject.toml)."""

from Cython.Build import cythonize
from setuptools import Extension, setup

KERNELS = ["nullspace", "active_set", "level_qp"]

setup(
    ext_modules=cythonize(
        [
            Extension(f"nao_imitation_env.hqp.{name}", [f"nao_imitation_env/hqp/{name}.pyx"])
            for name in KERNELS
        ],
        compiler_directives={"language_level": 3},
    )
)
