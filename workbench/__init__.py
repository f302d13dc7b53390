"""workbench: ultrasonic 3D positioning with a single base station.

After Dijk, van Berkel, Aarts and van Loenen, "Ultrasonic 3D Position
Estimation Using a Single Base Station" (EUSAI 2003). Layers, imports pointing
one way: cli -> match, capture -> dsp -> physics -> scene.
"""

__version__ = "0.1.0"
