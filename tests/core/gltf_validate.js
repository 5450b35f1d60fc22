// Validate one glTF/GLB file with the Khronos glTF validator; prints the report's issues as JSON.
// Usage: node gltf_validate.js <validator module dir> <file>
const fs = require("fs");
const path = require("path");
const validator = require(path.join(process.argv[2], "node_modules", "gltf-validator"));
const file = process.argv[3];
validator.validateBytes(new Uint8Array(fs.readFileSync(file)), {maxIssues: 0})
  .then((report) => console.log(JSON.stringify(report.issues)))
  .catch((error) => { console.error(String(error)); process.exit(2); });
