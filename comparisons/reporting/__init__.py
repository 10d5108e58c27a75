"""Reports: tables, figures and documents drawn only from saved results."""
