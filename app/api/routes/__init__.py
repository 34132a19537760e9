"""Routes grouped by resource: health, viewer, meshes, jobs, artifacts."""
