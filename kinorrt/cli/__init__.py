"""The `kinorrt` command: dispatch (`main`), `plan` and `bench`; flag types are in
`kinorrt.flags`."""
