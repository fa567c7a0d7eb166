"""Authentication: argon2 passwords, login sessions (cookie) and bearer tokens, CSRF,
login rate limiting."""
