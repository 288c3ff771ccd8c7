// Validates a glTF or GLB file with the Khronos glTF validator; prints the report's summary and
// messages, exits 1 when the report has an error. Usage: node validate.js FILE
const fs = require("fs");
const path = require("path");
const validator = require("gltf-validator");

const file = process.argv[2];
if (!file) {
  console.error("usage: node validate.js FILE");
  process.exit(2);
}
const bytes = new Uint8Array(fs.readFileSync(file));
validator
  .validateBytes(bytes, { uri: path.basename(file), maxIssues: 100 })
  .then((report) => {
    const issues = report.issues;
    console.log(
      `${file}: ${issues.numErrors} errors, ${issues.numWarnings} warnings, ` +
        `${issues.numInfos} infos, ${issues.numHints} hints`
    );
    for (const m of issues.messages) {
      console.log(`  severity ${m.severity} ${m.code} at ${m.pointer || ""}: ${m.message}`);
    }
    process.exit(issues.numErrors > 0 ? 1 : 0);
  })
  .catch((error) => {
    console.error(`${file}: the validator failed: ${error}`);
    process.exit(1);
  });
