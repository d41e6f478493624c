"""The version of bankc, the one place it is written (both distributions read it from here).

Its own module so that any module can name the version without importing the package root,
whose :func:`bankc.build` imports the compiler.
"""

__version__ = "0.2.0"
