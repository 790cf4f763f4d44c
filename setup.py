"""The compiled hot path of tactile-mw ports (``tactile_mw._fast``); everything else is in pyproject.toml.

The extension is optional: where it does not build (no C compiler), tactile-mw installs and runs on its
pure-Python path, which decides everything the same way, only slower.
"""

import numpy
from setuptools import Extension, setup

setup(
    ext_modules=[
        Extension(
            "tactile_mw._fast",
            ["tactile_mw/_fast.c"],
            include_dirs=[numpy.get_include()],
            extra_compile_args=[
                "-O2",
                "-std=c11",
                "-Wall",
                "-Wextra",
                "-Wno-unused-parameter",
                "-Wno-missing-field-initializers",
                "-Wno-cast-function-type",
            ],
            optional=True,
        )
    ]
)
