from skylane.haps_meta.service import main

raise SystemExit(main())
