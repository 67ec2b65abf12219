from skylane.gateway.service import main

raise SystemExit(main())
