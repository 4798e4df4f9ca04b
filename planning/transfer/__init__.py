"""Parts transfer: pose plans in the plane (ch. 2) and 1JOC feeding plans (ch. 3)."""
