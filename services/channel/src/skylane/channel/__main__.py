from skylane.channel.service import main

raise SystemExit(main())
