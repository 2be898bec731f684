"""The gait designer in the browser (``hgait design``): a face over the library, like the CLI.

:mod:`harmonic_gait.design.session` holds all the logic (edits, validation, views,
simulation, files) and is usable without a browser; :mod:`harmonic_gait.design.app` is
the page, built on viser; :mod:`harmonic_gait.design.shapes` draws the robot from its
MuJoCo model. Nothing in the package imports this subpackage.
"""
