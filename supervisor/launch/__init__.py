"""`dnmpc up`: the processes of a run, started and stopped compose-style."""
