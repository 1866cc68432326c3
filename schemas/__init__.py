"""impress's codeless USD schemas (schema.usda and its usdGenSchema output), shipped inside the package
as `impress.schemas` (pyproject.toml maps this folder there) and registered on `import impress`."""
