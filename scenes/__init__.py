"""The bundled scenes (Mitsuba 3 XML files and their meshes), installed as the package
``phongkit.scene_files`` so that a wheel carries them; see ``phongkit.scenes``."""
