# Tests that span components live here; unit tests sit beside their code.
