"""Robust visual self-modelling. Importing the package registers the config's ``${selfmodel_cache:}`` resolver
(:mod:`selfmodel.base.locations`), so any composition of ``conf/`` resolves the render cache's location."""

from selfmodel.base import locations  # noqa: F401 - registers the resolver that conf/config.yaml uses
