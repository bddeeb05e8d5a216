# No base controller: end-to-end learning (implies mode=e2e); the recovery controller takes over on terminals.
name: none
