"""Installs the add-on into the user's Blender and enables it (saved in the preferences).

  blender -b --python-exit-code 1 --python addon/install_addon.py -- --zip build/bodymodel-addon.zip
          [--extension-zip build/bodymodel-extension.zip]
  (no --factory-startup: the user's preferences are loaded, changed and saved)

Blender 4.2+ with --extension-zip: installed as an extension into the "user_default" repository
(its native module from the wheel of that Blender's Python). Otherwise (Debian's Blender 3.4, or
no extension zip) as a legacy add-on from --zip, which 4.2+ still supports. Prints where it went;
exit 1 with one sentence when it fails.
"""
import argparse
import sys


def main(argv):
    argv = argv[argv.index("--") + 1:] if "--" in argv else []
    ap = argparse.ArgumentParser(prog="install-addon")
    ap.add_argument("--zip", required=True)
    ap.add_argument("--extension-zip", default=None, help="the 4.2+ extension zip, used from Blender 4.2 on")
    ap.add_argument("--no-save", action="store_true", help="do not save the preferences")
    a = ap.parse_args(argv)
    import importlib

    import bpy  # first: with PyPI's bpy module, addon_utils exists only once bpy is imported
    import addon_utils
    as_extension = bool(a.extension_zip) and tuple(bpy.app.version) >= (4, 2, 0)
    source = a.extension_zip if as_extension else a.zip
    try:
        if as_extension:
            bpy.ops.extensions.package_install_files(filepath=source, repo="user_default", enable_on_install=True)
        else:
            bpy.ops.preferences.addon_install(filepath=source, overwrite=True)
    except RuntimeError as exc:
        print(f"install-addon: installing {source} failed: {str(exc).strip()}", file=sys.stderr)
        return 1
    if as_extension:
        names = [k for k in bpy.context.preferences.addons.keys() if k.endswith(".bodymodel")]
        mod = importlib.import_module(names[0]) if names else None
    else:
        addon_utils.modules_refresh()
        mod = addon_utils.enable("bodymodel", default_set=True, handle_error=None)
    if mod is None:
        print("install-addon: the add-on was installed but could not be enabled (see above)", file=sys.stderr)
        return 1
    if not a.no_save:
        bpy.ops.wm.save_userpref()
    problem = importlib.import_module(mod.__name__ + ".blender.common").native_problem()
    print(f"install-addon: Body Model {getattr(mod, '__version__', '?')} enabled in "
          f"Blender {bpy.app.version_string} from {mod.__file__}" + (" (as an extension)" if as_extension else ""))
    if problem:
        print(f"install-addon: warning: {problem}", file=sys.stderr)
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv))
