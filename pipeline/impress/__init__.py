"""impress: a USD production pipeline for motion capture and frequency-domain impression synthesis.

Importing the package puts the project's codeless USD schemas (schemas/) on the plugin path so that
`Usd.SchemaRegistry` knows ImpressionAPI and CaptureAPI before any stage is opened.
"""

from impress._schemas import register_schemas

register_schemas()

__all__ = ["register_schemas"]
