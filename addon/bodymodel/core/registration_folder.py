"""The output folder of a registration run (bpy-free): the one place that knows its layout.

    OUT/template.ply                 the template exactly as every registration used it (a cage:
    OUT/template.landmarks.json      quads kept, + template.subdivision.json, how it is subdivided)
    OUT/registered/<stem>.ply        the template's topology on scan <stem>, confidence colours
    OUT/registered/<stem>.json       its report (options, QA figures, seconds, scan + landmark files)
    OUT/rejected/<stem>.ply, .json   a registration the QA gate failed, to look at

`register` writes it (pipeline.register_directory), model-prior rounds rewrite registered/, and
build-model, evaluate and the rounds read it; every write is atomic (mesh_io.atomic_write).
"""
from __future__ import annotations

import json
import os
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from .landmarks import read_landmarks, write_landmarks
from .mesh_io import read_polygons, write_json, write_mesh

__all__ = ["RegistrationFolder"]


@dataclass(frozen=True)
class RegistrationFolder:
    root: Path                        # OUT: the template files
    registered_dir: Path              # OUT/registered (or the folder of registered shapes given)

    @classmethod
    def at(cls, out_dir: str | os.PathLike) -> "RegistrationFolder":
        """The folder a run writes into (OUT)."""
        root = Path(out_dir)
        return cls(root=root, registered_dir=root / "registered")

    @classmethod
    def containing(cls, path: str | os.PathLike) -> "RegistrationFolder":
        """The run a reader was pointed at: OUT itself, or its registered/ folder (the template
        files are then the parent's)."""
        path = Path(path)
        if (path / "registered").is_dir():
            return cls.at(path)
        return cls(root=path.parent, registered_dir=path)

    # --- paths ----------------------------------------------------------------------------------
    @property
    def rejected_dir(self) -> Path:
        return self.root / "rejected"

    @property
    def template_mesh(self) -> Path:
        return self.root / "template.ply"

    @property
    def template_landmarks(self) -> Path:
        return self.root / "template.landmarks.json"

    @property
    def template_subdivision(self) -> Path:
        return self.root / "template.subdivision.json"

    def shape(self, stem: str, *, rejected: bool = False) -> Path:
        return (self.rejected_dir if rejected else self.registered_dir) / f"{stem}.ply"

    def report(self, stem: str, *, rejected: bool = False) -> Path:
        return (self.rejected_dir if rejected else self.registered_dir) / f"{stem}.json"

    def registered_shapes(self) -> list[Path]:
        """The registered shapes' files (.ply), sorted ([] when there is no registered folder)."""
        if not self.registered_dir.is_dir():
            return []
        return sorted(p for p in self.registered_dir.iterdir() if p.suffix.lower() == ".ply")

    # --- writing --------------------------------------------------------------------------------
    def write_template(self, template) -> None:
        """The template exactly as used by every registration (pipeline.Template), and its landmarks;
        creates registered/ for the shapes."""
        from .subdivision import write_cage
        self.root.mkdir(parents=True, exist_ok=True)
        if template.subdivision is not None:  # the cage, quads kept, and how it is subdivided
            write_cage(self.template_mesh, template.subdivision.cage)
            write_json(self.template_subdivision, template.subdivision.metadata())
        else:
            write_mesh(self.template_mesh, template.mesh.vertices, template.mesh.faces)
        write_landmarks(self.template_landmarks, template.landmarks)
        self.registered_dir.mkdir(parents=True, exist_ok=True)

    def write_shape(self, stem: str, template, vertices: np.ndarray, colors: np.ndarray, *,
                    rejected: bool = False) -> None:
        """One scan's shape in the template's topology (pipeline.Template; a cage keeps its quads)
        with per-vertex colours (k,3) uint8, in registered/ or, when the QA gate failed it, rejected/."""
        self.shape(stem, rejected=rejected).parent.mkdir(parents=True, exist_ok=True)
        if template.subdivision is not None:  # the cage; refined vertex i < #C is cage vertex i's child
            from .subdivision import write_cage
            write_cage(self.shape(stem, rejected=rejected), template.subdivision.cage, vertices,
                       vertex_colors=colors[: template.vertex_count])
        else:
            write_mesh(self.shape(stem, rejected=rejected), vertices, template.mesh.faces, vertex_colors=colors)

    def write_report(self, stem: str, report: dict, *, rejected: bool = False) -> None:
        self.report(stem, rejected=rejected).parent.mkdir(parents=True, exist_ok=True)
        write_json(self.report(stem, rejected=rejected), report)

    def rewrite_registered(self, stem: str, vertices: np.ndarray, faces: np.ndarray, colors: np.ndarray,
                           report: dict) -> None:
        """A registered shape (triangles `faces`) and its report replaced (model-prior rounds)."""
        write_mesh(self.shape(stem), vertices, faces, vertex_colors=colors)
        self.write_report(stem, report)

    def remove(self, stem: str, *, rejected: bool = False) -> None:
        """A stem's shape and report in registered/ (or rejected/), where they exist."""
        for path in (self.shape(stem, rejected=rejected), self.report(stem, rejected=rejected)):
            try:
                path.unlink()
            except FileNotFoundError:
                pass

    # --- reading --------------------------------------------------------------------------------
    def read_report(self, stem: str) -> dict | None:
        """A registered shape's report, or None when it has none."""
        path = self.report(stem)
        return json.loads(path.read_text()) if path.is_file() else None

    def read_template_polygons(self):
        """template.ply as written (mesh_io.PolygonMesh: vertices, triangles, the cage's polygons),
        or None when there is none."""
        return read_polygons(self.template_mesh) if self.template_mesh.is_file() else None

    def read_template_landmarks(self) -> dict:
        return read_landmarks(self.template_landmarks) if self.template_landmarks.is_file() else {}

    def read_subdivision(self) -> dict | None:
        path = self.template_subdivision
        return json.loads(path.read_text()) if path.is_file() else None
