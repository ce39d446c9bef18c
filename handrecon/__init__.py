"""handrecon: live 3D hand reconstruction from two webcams and five fingertip colour markers.

The modules read as the pipeline (see README "How it works"):
sources -> rectify -> segment -> track -> reproject -> kinematics -> render.
"""

__version__ = "0.1.0"

FINGERS: tuple[str, ...] = ("thumb", "index", "middle", "ring", "little")
