"""Meshcat live view and self-contained HTML recordings of MuJoCo scenes."""

from hybrid_cola.viz.meshcat_viewer import MeshcatViewer, Recorder, ViewerConfig

__all__ = ["MeshcatViewer", "Recorder", "ViewerConfig"]
