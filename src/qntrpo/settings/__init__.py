"""The settings every algorithm shares, their validation, the retired settings and the named presets."""
