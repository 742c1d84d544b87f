"""Installs the add-on zip into the user's Blender and enables it (saved in the preferences).

  blender -b --python-exit-code 1 --python addon/install_addon.py -- --zip build/bodymodel-addon.zip
  (no --factory-startup: the user's preferences are loaded, changed and saved)

Works with Debian's Blender 3.4 and Blender 4.x (installed as a legacy add-on, which 4.2+ still
supports). Prints where it went; exit 1 with one sentence when it fails.
"""
import argparse
import sys


def main(argv):
    argv = argv[argv.index("--") + 1:] if "--" in argv else []
    ap = argparse.ArgumentParser(prog="install-addon")
    ap.add_argument("--zip", required=True)
    ap.add_argument("--no-save", action="store_true", help="do not save the preferences")
    a = ap.parse_args(argv)
    import addon_utils
    import bpy
    try:
        bpy.ops.preferences.addon_install(filepath=a.zip, overwrite=True)
    except RuntimeError as exc:
        print(f"install-addon: installing {a.zip} failed: {str(exc).strip()}", file=sys.stderr)
        return 1
    addon_utils.modules_refresh()
    mod = addon_utils.enable("bodymodel", default_set=True, handle_error=None)
    if mod is None:
        print("install-addon: the add-on was installed but could not be enabled (see above)", file=sys.stderr)
        return 1
    if not a.no_save:
        bpy.ops.wm.save_userpref()
    from bodymodel.blender.common import native_problem
    problem = native_problem()
    print(f"install-addon: Body Model {'.'.join(map(str, mod.bl_info['version']))} enabled in "
          f"Blender {bpy.app.version_string} from {mod.__file__}")
    if problem:
        print(f"install-addon: warning: {problem}", file=sys.stderr)
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv))
