"""Build hook for the one compiled piece: the int8-weight GEMM of the estimator's ``int8``
precision. It is optional: where no C compiler (or no OpenMP) is found the install goes on
without it and ``precision="int8"`` computes the same numbers with torch, only slower
(``safechem_core.ensemble.int8.native_kernel()`` says which is in use). Everything else is
declared in pyproject.toml."""

from setuptools import Extension, setup

setup(
    ext_modules=[
        Extension(
            "safechem_core.ensemble._int8gemm",
            ["safechem_core/ensemble/_int8gemm.c"],
            extra_compile_args=["-O3", "-fopenmp"],
            extra_link_args=["-fopenmp"],
            optional=True,
        )
    ]
)
