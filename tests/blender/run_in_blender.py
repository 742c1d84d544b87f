"""Runs the Blender tests inside Blender's own Python:

  BLENDER_USER_SCRIPTS=$(mktemp -d) BODYMODEL_ADDON_ZIP=build/bodymodel-addon.zip \
  blender -b --factory-startup --python-exit-code 1 --python tests/blender/run_in_blender.py -- [pytest args]

The same tests run under a Python with PyPI's bpy module:  .venv-bpy/bin/python -m pytest tests/blender
"""
import sys
from pathlib import Path

import pytest

HERE = Path(__file__).resolve().parent
args = sys.argv[sys.argv.index("--") + 1:] if "--" in sys.argv else []
sys.exit(pytest.main(["-q", "-p", "no:cacheprovider", "--rootdir", str(HERE), str(HERE)] + args))
