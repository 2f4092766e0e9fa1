"""Planning client: object -> layers -> grid points -> modified-DFS -> modified-GA -> layer cascade -> job (ch. 3)."""
