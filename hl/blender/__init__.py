"""hl's Blender add-on.

The add-on's sources are in :mod:`hl.blender.addon` (shipped as package data);
they run inside Blender's own Python, which has no torch and perhaps no numpy,
so they import nothing of hl and call hl's commands as subprocesses.
``hl blender-addon -o hl_blender.zip`` (:mod:`hl.blender.cli`) packs them into
the zip that Blender installs, with the path of the ``hl`` that wrote it as
the add-on's default executable.
"""
