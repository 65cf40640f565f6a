"""Readers and writers of file formats, one module each; every module registers itself.

Adding a format: create ``formats/readers/<name>.py`` that builds datasets with a
kind's ``from_numpy`` constructor and calls :func:`formats.registry.register`.
The registry imports every module here the first time a format is looked up.
"""
