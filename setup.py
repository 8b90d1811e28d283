"""The package list (everything else is in pyproject.toml, which cannot combine a package
search with a package that lives outside the searched folder): the library found under
src/ and the CLI from cli/, as pyproject's package-dir maps them."""

from setuptools import find_namespace_packages, setup

setup(packages=[*find_namespace_packages("src", include=["activescout*"]), "activescout.cli"])
