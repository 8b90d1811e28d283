"""The package list (everything else is in pyproject.toml, which cannot combine a package
search with packages that live outside the searched folder): the library found under src/,
the CLI from cli/ and the bundled maps from maps/, as pyproject's package-dir maps them."""

from setuptools import find_namespace_packages, setup

setup(packages=[*find_namespace_packages("src", include=["activescout*"]),
                "activescout.cli", "activescout._bundled_maps"])
