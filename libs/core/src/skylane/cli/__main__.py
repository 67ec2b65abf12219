from skylane.cli.app import app

app()
