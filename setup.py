"""Build of the one compiled module, cdprl.drives (Cython); everything else is in pyproject.toml.

IEEE semantics as in Python: no fast-math, no fused multiply-add contraction (GCC contracts a * b + c by
default where the target has FMA), so the kernels give the bits of the Python formulas they replace.
"""

from Cython.Build import cythonize
from setuptools import Extension, setup

setup(
    ext_modules=cythonize(
        [
            Extension(
                "cdprl.drives",
                ["src/cdprl/drives.pyx"],
                extra_compile_args=["-O2", "-fno-fast-math", "-ffp-contract=off"],
            )
        ],
        compiler_directives={"language_level": 3},
    )
)
