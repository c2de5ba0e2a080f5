"""seeme_ros: live estimation of a headset wearer's 3D body from the interactee and the scene (SEE-ME, WACV 2025)."""

__version__ = "0.1.0"
