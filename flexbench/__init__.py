"""flexbench: a physics-in-the-loop benchmark for controllers of robot arms with elastic joints.

Data flows one way: scenario -> plant + nominal model + controller -> episode -> metrics ->
results files and a Rerun recording. See README.md and docs/.
"""

__version__ = "0.1.0"

__all__ = ["__version__"]
