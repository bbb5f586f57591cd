"""What every domain shares: settings, database, ORM tables, errors, audit, migrations."""
