"""JSON Schemas for every sidecar and table the toolkit writes or reads (package data).

Installed as ``cogdata.schemas``; load them with :func:`cogdata.schemas_io.load_schema`.
"""
