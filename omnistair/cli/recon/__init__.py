"""`omnistair recon ...` and `omnistair bench recon`: one module per command."""
