"""The cell: its model (:mod:`.model`, frozen SI values), the TOML file loader (:mod:`.loader`)
and the small TOML reader that names file and field in every error (:mod:`.schema`).

``docs/cells.md`` is the file format's reference; ``cells/default.toml`` the embedded default.
"""
