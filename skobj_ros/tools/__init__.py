"""Tools a user starts that are neither nodes nor bag tools: the live demo."""
