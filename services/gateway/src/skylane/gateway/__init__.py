"""skylane.gateway: REST API for episodes, the episode registry, and the Rerun recorder."""
