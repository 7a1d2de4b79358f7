"""Build hook: generate the gRPC stubs (cairn/v1/) from ../proto before
setuptools looks at the packages.

It runs on every setup command (egg_info, build, sdist, editable installs),
because setuptools checks that ``cairn/v1`` exists before any build step. A
build from an sdist, which has no ../proto, keeps the stubs the sdist
carries. Everything else about the package is in pyproject.toml.
"""

import os
import sys

from setuptools import setup

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
import build_stubs

build_stubs.generate()
setup()
