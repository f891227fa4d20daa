"""The root conftest of the tests.  pytest puts this folder on ``sys.path`` for it, so
every test module can import the helpers kept here: ``real_data`` (where the real
recordings are: ``$RDBEV_TEST_DATA``)."""
