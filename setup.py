"""Build hook for the one compiled piece: the estimator's kernels (`safechem_core/ensemble/
_native.c`: the int8-weight GEMM of ``precision="int8"``, one env's bfloat16 GEMM and the fused
LSTM update). It is optional: where no C compiler (or no OpenMP) is found the install goes on
without it and the estimator computes the same numbers with torch, only slower
(``safechem_core.ensemble.native.kernel()`` says which is in use). Everything else is declared
in pyproject.toml."""

from setuptools import Extension, setup

setup(
    ext_modules=[
        Extension(
            "safechem_core.ensemble._native",
            ["safechem_core/ensemble/_native.c"],
            extra_compile_args=["-O3", "-fopenmp"],
            extra_link_args=["-fopenmp"],
            optional=True,
        )
    ]
)
