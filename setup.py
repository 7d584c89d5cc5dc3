"""Packages for setuptools (the rest of the metadata is in pyproject.toml).

``configs/`` (vehicle files, run, study, tuning and landing configs) is shipped inside the
package as ``jaxfc/data``, so that an installed jaxfc finds its vehicles and flies the
default run, study and tuning from any folder; the repository keeps the one copy under
``configs/`` (:data:`jaxfc.vehicles.PROJECT_CONFIGS` finds either). pyproject.toml cannot
map a directory to a subpackage beside a package search, hence this file.
"""

from setuptools import find_packages, setup

setup(
    packages=[*find_packages(include=["jaxfc", "jaxfc.*"]), "jaxfc.data"],
    package_dir={"jaxfc.data": "configs"},
)
