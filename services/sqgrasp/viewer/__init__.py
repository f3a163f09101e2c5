"""A browser viewer of an object: its mesh, superquadrics and grasp candidates (REST app, /viewer)."""
