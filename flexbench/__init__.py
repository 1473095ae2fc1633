"""flexbench: a physics-in-the-loop benchmark for controllers of robot arms with elastic joints.

Data flows one way: scenario -> plant + nominal model + controller -> episode -> metrics ->
results files and a Rerun recording. See README.md and docs/.
"""

__version__ = "0.1.0"

__all__ = ["__version__"]


def _register_envs() -> None:
    # The Gymnasium ids (flexbench.envs), only when gymnasium is imported already: importing it here
    # would cost every `import flexbench` a few tenths of a second.
    import sys

    if "gymnasium" in sys.modules:
        from .envs import register_envs

        register_envs()


_register_envs()
