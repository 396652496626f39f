"""The `kinorrt` command: dispatch (`main`), `plan`, `bench`, and shared flag types (`types`)."""
