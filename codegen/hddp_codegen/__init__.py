"""hddp codegen stage: Pinocchio model data -> CasADi expressions -> C for the Rust solver.

Subcommands (``scripts/codegen --help``):

- ``derive-model``: reduce and lump a URDF into the project's own URDF (``models/``);
- ``fixtures``: reference values from Pinocchio for the Rust tests (``tests/fixtures/``);
- ``generate``: C sources, header and manifest of a robot (``generated/<name>/``).
"""

#: Version of the generated-code format; build.rs refuses manifests of another version.
CODEGEN_VERSION = "3"
