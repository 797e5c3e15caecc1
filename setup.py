"""Package layout (everything else is in pyproject.toml).

The repository's top-level conf/ is the one source of the configs: DVC, Hydra and the
tests read it there. The wheel ships it as the package data ``uwpose/conf`` (mapped
with ``package_dir``), which ``uwpose.config`` reads when uwpose runs outside a clone.
Each conf/ subfolder is listed as a (data-only) package so that setuptools copies its
files (YAML, and any mesh a scene names); a new config group needs no edit here.
"""

from setuptools import find_namespace_packages, find_packages, setup

CONF = ["uwpose.conf", *(f"uwpose.conf.{name}" for name in find_namespace_packages("conf"))]

setup(
    packages=[*find_packages("src"), *CONF],
    package_dir={"": "src", "uwpose.conf": "conf"},
    package_data={name: ["*"] for name in CONF},
)
