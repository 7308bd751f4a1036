"""Build the compiled modules: the hierarchy's kernels and the MVNX number scanner (everything
else is in pyproject.toml)."""

from Cython.Build import cythonize
from setuptools import Extension, setup

KERNELS = ["hqp.nullspace", "hqp.active_set", "hqp.level_qp", "human.decimals"]

setup(
    ext_modules=cythonize(
        [
            Extension(
                f"nao_imitation_env.{name}", [f"nao_imitation_env/{name.replace('.', '/')}.pyx"]
            )
            for name in KERNELS
        ],
        compiler_directives={"language_level": 3},
    )
)
