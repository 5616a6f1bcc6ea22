"""The config's allowed values and checks; importing any part of it registers the config's own resolvers
(:mod:`selfmodel.config.resolvers`), so ``${add:...}`` resolves in every command that reads the config."""

from selfmodel.config.resolvers import register_resolvers

register_resolvers()
