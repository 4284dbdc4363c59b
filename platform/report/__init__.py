"""MLflow -> pandas -> the paper's figures and tables (written under reports/)."""
