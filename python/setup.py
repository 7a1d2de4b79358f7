"""Build hooks: generate the gRPC stubs from ../proto before building.

Everything else about the package is in pyproject.toml.
"""

import os
import sys

from setuptools import setup
from setuptools.command.build_py import build_py
from setuptools.command.sdist import sdist

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
import build_stubs  # noqa: E402


class BuildPyWithStubs(build_py):
    """build_py that first writes cairn/v1/ from the proto files."""

    def run(self):
        build_stubs.generate()
        super().run()


class SdistWithStubs(sdist):
    """sdist that carries the generated stubs, so that a wheel built from it
    needs no proto files."""

    def run(self):
        build_stubs.generate()
        super().run()


setup(cmdclass={"build_py": BuildPyWithStubs, "sdist": SdistWithStubs})
